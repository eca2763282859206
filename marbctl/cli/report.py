"""``marbctl report``: an experiment's success tables, findings and figures beside the paper's."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from marbctl.report.source import ReportSourceError
from marbctl.store.migration import StoreError


class ReportFormat(StrEnum):
    """How the report is written."""

    text = "text"
    markdown = "markdown"
    json = "json"
    csv = "csv"


#: Where ``--format markdown`` writes when no ``--out`` is given.
DEFAULT_MARKDOWN_DIR = Path("report")


def report(
    experiment: Annotated[
        str | None,
        typer.Argument(help="Experiment name; may be left out when the database holds one."),
    ] = None,
    db: Annotated[Path, typer.Option("--db", help="Results database (SQLite).")] = Path("marb.db"),
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help=(
                "Directory for the report and its figures (PNG and SVG in OUT/figures). "
                "markdown writes OUT/report.md (default ./report); json and csv write "
                "OUT/report.json or OUT/cells.csv instead of printing; text draws the figures. "
                "A path ending in .md, .json or .csv names the document itself (figures go "
                "to figures/ beside it)."
            ),
        ),
    ] = None,
    fmt: Annotated[
        ReportFormat, typer.Option("--format", help="text, markdown, json or csv.")
    ] = ReportFormat.text,
    cell: Annotated[
        list[str] | None,
        typer.Option(
            "--cell",
            help=(
                "Cells whose population fitness over time to draw, as key=value,... over "
                "memory_genome, task, recombination, parents, variant (repeatable); default one "
                "per set at p = 6."
            ),
        ),
    ] = None,
) -> None:
    """Report an experiment's success rates, findings and figures beside the paper's.

    Success per set (p >= 2) and per cell with 95 % intervals, the paper's published figures
    beside them; inside the runs, the share of robots positive in a successful run, whether the
    failed runs never had a positive robot or lost it, and when runs first had one; its four
    findings each with a statistical test; the exploit guard (moving and blocked shares, for all
    robots and for the successful ones) and behaviour groups per cell; and the figures of the
    paper's Fig. 4-11. Works on an unfinished experiment and says how much of it is done.
    """
    # Imported here: scipy and matplotlib take seconds to load, which other commands (and
    # --help) should not wait for.
    from marbctl.report.document import print_report, to_csv, to_json, to_markdown
    from marbctl.report.generate import generate_report

    if fmt is ReportFormat.markdown and out is None:
        out = DEFAULT_MARKDOWN_DIR
    document: str | None = None
    if out is not None and out.suffix in (".md", ".json", ".csv"):
        out, document = out.parent, out.name
    figures = (
        out / "figures"
        if out is not None and fmt in (ReportFormat.markdown, ReportFormat.text)
        else None
    )
    try:
        result = generate_report(db, experiment, figures_dir=figures, cells=cell or ())
    except (StoreError, ReportSourceError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1) from None
    if fmt is ReportFormat.text:
        # Rich takes the terminal's width, or COLUMNS where that is set (or nothing is a terminal).
        print_report(result, Console())
        return
    if fmt is ReportFormat.markdown:
        text, name = to_markdown(result), "report.md"
    elif fmt is ReportFormat.json:
        text, name = json.dumps(to_json(result), indent=2) + "\n", "report.json"
    else:
        text, name = to_csv(result), "cells.csv"
    if out is None:
        typer.echo(text, nl=False)
        return
    name = document or name
    out.mkdir(parents=True, exist_ok=True)
    (out / name).write_text(text, encoding="utf-8")
    done, total = result.tables.progress
    typer.echo(f"wrote {out / name} ({done} of {total} runs finished)")
