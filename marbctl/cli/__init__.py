"""The ``marbctl`` command: one module per command or command group, composed here."""

from __future__ import annotations

from typing import Annotated

import typer

import marbctl
from marbctl.cli import db, replay, report, run, show, status, validate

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
app.command("show-automaton")(show.show_automaton)
app.command("replay")(replay.replay_command)


def main() -> None:
    """Entry point of the ``marbctl`` console script."""
    app()
