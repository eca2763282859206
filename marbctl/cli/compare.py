"""``marbctl compare``: two readings' runs compared pair by pair, on the same cells and seeds."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table


class CompareFormat(StrEnum):
    """How the comparison is written."""

    text = "text"
    markdown = "markdown"
    json = "json"


def compare(
    base: Annotated[
        str,
        typer.Argument(
            help="The base side: an experiment's name, or name:key=value,... for its runs with "
            "those values of settings it varies."
        ),
    ],
    other: Annotated[str, typer.Argument(help="The other side, written the same way.")],
    db: Annotated[
        Path, typer.Option("--db", help="Results database (SQLite) of the base side.")
    ] = Path("marb.db"),
    other_db: Annotated[
        Path | None,
        typer.Option("--other-db", help="Database of the other side; default --db."),
    ] = None,
    fmt: Annotated[
        CompareFormat, typer.Option("--format", help="text, markdown or json.")
    ] = CompareFormat.text,
    out: Annotated[
        Path | None,
        typer.Option("--out", help="File to write the markdown or json document to."),
    ] = None,
) -> None:
    """Compare two readings run by run: successful robots and runs, paired on cell and seed.

    Runs pair when they have the same Memory Genome, task, recombination, parents and seed (and
    the same values of every other varied setting that the sides do not select on), as runs of
    experiment files with the same base seed and grid do. Shown overall (p >= 2), per set and per
    p: the two sides' rates, the mean paired difference in successful robots with a bootstrap
    interval and the Wilcoxon signed-rank test, the pairs where only one run succeeded with
    McNemar's exact test, and each side's exploit guard.
    """
    # Imported here: scipy takes a second to load, which --help should not wait for.
    from marbctl.report.paired import (
        GUARD_HEADER,
        HEADER,
        compare_sides,
        guard_cells,
        load_side,
        row_cells,
        to_json,
        to_markdown,
    )
    from marbctl.store.storage import Storage

    with Storage(db, create=False) as storage:
        base_side = load_side(storage, base)
        if other_db is None:
            other_side = load_side(storage, other)
    if other_db is not None:
        with Storage(other_db, create=False) as storage:
            other_side = load_side(storage, other)
    comparison = compare_sides(base_side, other_side)
    if fmt is CompareFormat.text:
        console = Console()
        table = Table(title=f"{other} against {base}, paired", title_justify="left")
        for i, name in enumerate(["group", *HEADER]):
            table.add_column(name, justify="left" if i == 0 else "right")
        for row in comparison.rows:
            table.add_row(*row_cells(row))
        console.print(table)
        guard = Table(title="Exploit guard (paired runs, p >= 2)", title_justify="left")
        for i, name in enumerate(GUARD_HEADER):
            guard.add_column(name, justify="left" if i == 0 else "right")
        for g in comparison.guards:
            guard.add_row(*guard_cells(g))
        console.print(guard)
        console.print(
            f"finished runs without a partner: {comparison.unpaired_base} of {base}, "
            f"{comparison.unpaired_other} of {other}"
        )
        return
    text = (
        to_markdown(comparison)
        if fmt is CompareFormat.markdown
        else json.dumps(to_json(comparison), indent=2) + "\n"
    )
    if out is None:
        typer.echo(text, nl=False)
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    typer.echo(f"wrote {out}")
