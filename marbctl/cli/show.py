"""``marbctl show-automaton``: an automaton from a file or the store, as text, JSON or a graph."""

from __future__ import annotations

import json
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from marbctl.errors import MarbctlError
from marbctl.model.automaton import Automaton, AutomatonError
from marbctl.report.automaton_view import (
    GraphvizError,
    analyze,
    graphviz_program,
    render_dot,
    render_image,
    render_mermaid,
    render_text,
    simplify,
)
from marbctl.report.source import ReportSourceError, stored_genome
from marbctl.store.migration import StoreError
from marbctl.store.storage import Storage


class ShowFormat(StrEnum):
    """How the automaton is shown."""

    text = "text"
    json = "json"
    dot = "dot"
    mermaid = "mermaid"
    svg = "svg"
    png = "png"


#: The format each extension of --out means, for --out without --format.
SUFFIX_FORMATS = {
    ".txt": ShowFormat.text,
    ".json": ShowFormat.json,
    ".dot": ShowFormat.dot,
    ".gv": ShowFormat.dot,
    ".mmd": ShowFormat.mermaid,
    ".svg": ShowFormat.svg,
    ".png": ShowFormat.png,
}


class SourceError(MarbctlError, ValueError):
    """A FILE or RUN ROBOT argument that names no automaton."""


class OutputFormatError(MarbctlError, ValueError):
    """An --out path whose extension gives no format or contradicts --format."""


def output_format(fmt: ShowFormat | None, out: Path | None) -> ShowFormat:
    """The format to write: --format if given, else the one --out's extension names, else text.

    Raises:
        OutputFormatError: --out has an extension of no known format and no --format is given,
            or its extension names another format than --format.
    """
    implied = SUFFIX_FORMATS.get(out.suffix.lower()) if out is not None else None
    if fmt is None:
        if out is None:
            return ShowFormat.text
        if implied is None:
            known = ", ".join(SUFFIX_FORMATS)
            raise OutputFormatError(
                f"{out}: no format for the extension {out.suffix or '(none)'!r}; expected one "
                f"of {known}, or give --format"
            )
        return implied
    if out is not None and implied is not None and implied is not fmt:
        raise OutputFormatError(
            f"{out}: the extension says {implied.value}, --format says {fmt.value}; "
            f"write {out.with_suffix('.' + _suffix(fmt))} or leave out --format"
        )
    return fmt


def _suffix(fmt: ShowFormat) -> str:
    return {"text": "txt", "mermaid": "mmd"}.get(fmt.value, fmt.value)


def load_automaton(
    target: str, robot: int | None, memory: bool, db: Path
) -> tuple[Automaton, str, str]:
    """The automaton a FILE or RUN ROBOT argument names.

    Returns:
        The automaton, a one-line description of where it came from, and a file stem for
        images.

    Raises:
        SourceError: the file is missing or invalid, or RUN is not a number.
        StoreError: the database cannot be read, or has no such run.
        ReportSourceError: the run has no such robot or automaton.
    """
    if robot is None:
        if memory:
            raise SourceError("--memory needs RUN ROBOT, not a FILE")
        path = Path(target)
        if not path.is_file():
            raise SourceError(f"no automaton file {target!r} (to read the store, give RUN ROBOT)")
        try:
            automaton = Automaton.from_json(path.read_text(encoding="utf-8"))
        except AutomatonError as error:
            raise SourceError(f"{path}: {error}") from None
        return automaton, str(path), path.stem
    try:
        run_id = int(target)
    except ValueError:
        raise SourceError(f"RUN must be a run id (an integer), got {target!r}") from None
    with Storage(db, create=False) as storage:
        genome = stored_genome(storage, run_id, robot, memory)
    run = genome.run
    where = (
        f"run {run_id} robot {robot} ({genome.kind}, fitness {genome.fitness:g}): "
        f"{'MG' if run.memory_genome else 'no MG'}, {run.task}, {run.recombination}, "
        f"p = {run.parents}, seed {run.seed}"
    )
    return genome.automaton, where, f"run{run_id}_robot{robot}{'_memory' if memory else ''}"


def show_automaton(
    target: Annotated[str, typer.Argument(help="An automaton JSON file, or a run id (RUN).")],
    robot: Annotated[
        int | None, typer.Argument(help="With RUN: the robot (0-based) whose genome to show.")
    ] = None,
    memory: Annotated[
        bool, typer.Option("--memory", help="Show the robot's stored Memory Genome.")
    ] = False,
    fmt: Annotated[
        ShowFormat | None,
        typer.Option(
            "--format",
            help="text, json, dot, mermaid, svg or png; default: from --out's extension, or text.",
        ),
    ] = None,
    simplified: Annotated[
        bool,
        typer.Option(
            "--simplify",
            help="Show the equivalent smaller automaton (dead parts and constants removed).",
        ),
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help=(
                "Write to this file; .txt, .json, .dot/.gv, .mmd, .svg or .png choose the format "
                "(svg/png default: STEM.svg / STEM.png)."
            ),
        ),
    ] = None,
    db: Annotated[Path, typer.Option("--db", help="Results database (SQLite).")] = Path("marb.db"),
) -> None:
    """Show an automaton from a file or the store as text, JSON, DOT, Mermaid, SVG or PNG.

    States carry their operations, transitions their conditions (true/false as t/f) in their
    order, the initial state is marked by an entry arrow, and the parts that can never act
    (unreachable states, transitions that never fire) are marked or painted gray, as in the
    paper's Fig. 16. svg and png are laid out by Graphviz's `dot` when it is installed, and drawn
    with matplotlib otherwise.
    """
    try:
        fmt = output_format(fmt, out)
        automaton, where, stem = load_automaton(target, robot, memory, db)
    except (OutputFormatError, SourceError, StoreError, ReportSourceError) as error:
        typer.echo(f"error: {error}", err=True)
        raise typer.Exit(1) from None
    if simplified:
        before = (len(automaton.states), automaton.n_transitions)
        automaton = simplify(automaton)
        where += (
            f"; simplified from {before[0]} states and {before[1]} transitions to "
            f"{len(automaton.states)} and {automaton.n_transitions}"
        )
    if fmt in (ShowFormat.svg, ShowFormat.png):
        try:
            image = render_image(automaton, fmt.value, title=where)
        except GraphvizError as error:
            typer.echo(f"error: {error}", err=True)
            raise typer.Exit(1) from None
        path = out or Path(f"{stem}.{fmt.value}")
        path.write_bytes(image)
        how = (
            "laid out by Graphviz"
            if graphviz_program()
            else "drawn with matplotlib; Graphviz's dot, when installed, lays out better"
        )
        typer.echo(f"wrote {path} ({how})")
        return
    if fmt is ShowFormat.text:
        analysis = analyze(automaton)
        text = f"{where}\n{render_text(automaton, analysis)}\n"
    elif fmt is ShowFormat.json:
        text = json.dumps(automaton.to_json(), indent=2) + "\n"
    elif fmt is ShowFormat.dot:
        text = render_dot(automaton)
    else:
        text = render_mermaid(automaton)
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {out}")
