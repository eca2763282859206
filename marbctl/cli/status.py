"""``marbctl status``: the experiments of a results database and how far each is."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich import box
from rich.console import Console
from rich.table import Table

from marbctl.store.migration import StoreError
from marbctl.store.models import RUN_STATUSES
from marbctl.store.storage import Storage


def status(
    db: Annotated[Path, typer.Option("--db", help="Results database (SQLite).")] = Path("marb.db"),
) -> None:
    """Show each experiment with its runs by status and its progress."""
    try:
        with Storage(db, create=False) as storage:
            progress = storage.progress()
    except StoreError as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1) from None
    if not progress:
        typer.echo(f"no experiments in {db}")
        return
    # Rich takes the terminal's width (or COLUMNS); in a narrow one, names fold onto more lines
    # rather than being cut, and the light box leaves them the room of the vertical rules.
    table = Table(title=str(db), box=box.SIMPLE_HEAD, show_edge=False)
    table.add_column("experiment", overflow="fold")
    table.add_column("runs", justify="right", overflow="fold")
    for name in RUN_STATUSES:
        table.add_column(name, justify="right", overflow="fold")
    table.add_column("progress", justify="right", overflow="fold")
    for experiment in progress:
        share = 100.0 * experiment.done / experiment.total if experiment.total else 100.0
        table.add_row(
            experiment.name,
            str(experiment.total),
            *(str(experiment.counts[name]) for name in RUN_STATUSES),
            f"{share:.1f} %",
        )
    Console().print(table)
    for experiment in progress:
        if experiment.stale:
            typer.echo(
                f"{experiment.name}: {experiment.stale} running runs belong to a coordinator "
                "that has stopped; the next `marbctl run` of the file runs them again"
            )
