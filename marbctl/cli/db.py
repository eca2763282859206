"""``marbctl db``: the results database's schema revision."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from marbctl.store.migration import head_revision, upgrade_command
from marbctl.store.migration import upgrade as upgrade_store
from marbctl.store.storage import StoreError, file_revision

app = typer.Typer(
    help="Inspect and upgrade the schema of a results database.", no_args_is_help=True
)

DbOption = Annotated[Path, typer.Option("--db", help="Results database (SQLite).")]


def _existing(db: Path) -> Path:
    if not db.is_file():
        raise StoreError(f"no database at {db}")
    return db


@app.command()
def upgrade(db: DbOption = Path("marb.db")) -> None:
    """Migrate the database to the schema this marbctl uses (back the file up first)."""
    file_revision(_existing(db))  # refuses a foreign or damaged file before writing to it
    before, after = upgrade_store(db)
    if before == after:
        typer.echo(f"{db}: already at revision {after} (head)")
    else:
        typer.echo(f"{db}: upgraded from revision {before} to {after} (head)")


@app.command()
def current(db: DbOption = Path("marb.db")) -> None:
    """Print the database's schema revision and whether it is the one this marbctl uses."""
    revision = file_revision(_existing(db))
    head = head_revision()
    if revision == head:
        typer.echo(f"{db}: revision {revision} (head)")
    elif revision is None:
        typer.echo(f"{db}: empty, no schema yet (head is {head})")
    else:
        typer.echo(
            f"{db}: revision {revision}, head is {head}; upgrade with: {upgrade_command(db)}"
        )
        raise typer.Exit(1)
