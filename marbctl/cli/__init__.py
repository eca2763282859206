"""The ``marbctl`` command: one module per command or command group, composed here."""

from __future__ import annotations

import functools
import sqlite3
from collections.abc import Callable
from typing import Annotated, Any, NoReturn

import typer
from sqlalchemy.exc import DBAPIError

import marbctl
from marbctl.cli import compare, db, replay, report, run, show, status, validate
from marbctl.errors import MarbctlError
from marbctl.store.storage import is_file_error


def _handled(command: Callable[..., Any]) -> Callable[..., Any]:
    """``command`` with marbctl's errors turned into one line on stderr and exit status 1.

    Every command lets :class:`~marbctl.errors.MarbctlError` propagate to here. A database
    error that a reader meets past the store's checks (a page damaged after the file was
    opened) is reported the same way: it is the file, not marbctl, that is broken.
    """

    @functools.wraps(command)
    def handled(*args: Any, **kwargs: Any) -> Any:
        try:
            return command(*args, **kwargs)
        except MarbctlError as error:
            _fail(str(error))
        except DBAPIError as error:
            if not is_file_error(error):
                raise
            _fail(f"the results database cannot be used: {error.orig}")
        except sqlite3.DatabaseError as error:
            if not (
                isinstance(error, sqlite3.OperationalError) or type(error) is sqlite3.DatabaseError
            ):
                raise
            _fail(f"the results database cannot be used: {error}")

    return handled


def _fail(message: str) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(1)


app = typer.Typer(
    name="marbctl",
    help="Run, store and report evolutionary swarm-robotics studies of MARB automata.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"marbctl {marbctl.__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option("--version", callback=_version, is_eager=True, help="Print the version."),
    ] = False,
) -> None:
    """Run, store and report evolutionary swarm-robotics studies of MARB automata."""


app.command("validate")(validate.validate)
app.command("run")(run.run)
app.command("status")(status.status)
app.add_typer(db.app, name="db")
app.command("report")(report.report)
app.command("compare")(compare.compare)
app.command("show-automaton")(show.show_automaton)
app.command("replay")(replay.replay_command)
for _info in (*app.registered_commands, *db.app.registered_commands):
    if _info.callback is not None:
        _info.callback = _handled(_info.callback)


def main() -> None:
    """Entry point of the ``marbctl`` console script."""
    app()
