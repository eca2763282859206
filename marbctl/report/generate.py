"""``marbctl report`` as one library call: read the store, build the report, draw the figures."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path

from marbctl.report.document import Report, build_report
from marbctl.report.figures import (
    fitness_over_time_figure,
    grouped_bars_figure,
    parent_count_figure,
    save,
)
from marbctl.report.groups import DEFAULT_RULE, Group, count_groups
from marbctl.report.source import (
    ExperimentData,
    ReportSourceError,
    cell_matches,
    choose_experiment,
    fitness_series,
    load_experiment_data,
    parse_cell_filter,
    run_groups,
)
from marbctl.report.tables import RECOMBINATIONS, CellKey
from marbctl.store.queries import Activity, window_activity
from marbctl.store.storage import Storage

#: The parent count whose fitness over time is drawn by default, as in the paper's Fig. 5/6.
DEFAULT_TIME_PARENTS = 6
#: With more sets than this (a screening's variants), no fitness-over-time figure is drawn unless
#: cells are named: a figure per variant of a 64-cell grid would be 20 MB of near-identical plots.
DEFAULT_TIME_SETS = 8
#: With more variants than this (a factorial screening's), no per-variant figure (parent counts,
#: grouped bars) is drawn: a 2^8 screening made 512 files, 37 MB, that its "Per setting" table
#: says better.
MAX_FIGURE_VARIANTS = 8


def generate_report(
    db: Path,
    experiment: str | None = None,
    figures_dir: Path | None = None,
    figures_prefix: Path = Path("figures"),
    cells: Sequence[str] = (),
) -> Report:
    """Read an experiment from the store and build its report, drawing figures if asked.

    Args:
        db: the results database.
        experiment: the experiment's name; None for the database's only experiment.
        figures_dir: where to write the figures (PNG and SVG); None draws none.
        figures_prefix: how the report refers to ``figures_dir`` (relative to the report).
        cells: cell selections ("parents=6,task=gate_passing") for the fitness-over-time
            figures; none draws one per set at p = 6 (or the largest p below it).

    Raises:
        StoreError: the database cannot be opened.
        ReportSourceError: no such experiment, or a selection that matches no cell.
    """
    with Storage(db, create=False) as storage:
        record = choose_experiment(storage, experiment)
        data = load_experiment_data(storage, record)
        groups = _groups(storage, data)
        activity = _activity(storage, data, successful_only=False)
        successful_activity = _activity(storage, data, successful_only=True)
        report = build_report(
            record.name,
            record.description,
            data.shared_settings,
            record.grid,
            data.runs,
            groups,
            activity,
            successful_activity,
        )
        if figures_dir is not None:
            _figures(storage, data, report, figures_dir, figures_prefix, cells)
    return report


def _groups(storage: Storage, data: ExperimentData) -> dict[CellKey, dict[Group, int]]:
    totals: dict[CellKey, dict[Group, int]] = {}
    for stored, run in zip(data.stored, data.runs, strict=True):
        if not run.finished:
            continue
        total = totals.setdefault(run.cell, dict.fromkeys(Group, 0))
        for group, n in count_groups(run_groups(storage, stored)).items():
            total[group] += n
    return totals


def _activity(
    storage: Storage, data: ExperimentData, *, successful_only: bool
) -> dict[CellKey, Activity]:
    per_run = window_activity(
        storage,
        data.experiment.experiment_id,
        DEFAULT_RULE.window,
        successful_only=successful_only,
    )
    totals: dict[CellKey, Activity] = {}
    for stored, run in zip(data.stored, data.runs, strict=True):
        if stored.run_id in per_run:
            totals[run.cell] = totals.get(run.cell, Activity()) + per_run[stored.run_id]
    return totals


def _time_cells(data: ExperimentData, selections: Sequence[str]) -> list[CellKey]:
    present = sorted({r.cell for r in data.runs if r.finished})
    if selections:
        chosen: list[CellKey] = []
        for text in selections:
            wanted = parse_cell_filter(text)
            matched = [c for c in present if cell_matches(c, wanted)]
            if not matched:
                raise ReportSourceError(f"cell selection {text!r} matches no finished cell")
            chosen += [c for c in matched if c not in chosen]
        return chosen
    by_set: dict[object, list[CellKey]] = defaultdict(list)
    for cell in present:
        by_set[cell.set_key].append(cell)
    if len(by_set) > DEFAULT_TIME_SETS:
        return []
    picks = []
    for cells in by_set.values():
        below = [c for c in cells if c.parents <= DEFAULT_TIME_PARENTS]
        picks.append(max(below or cells, key=lambda c: c.parents))
    return picks


def _figures(
    storage: Storage,
    data: ExperimentData,
    report: Report,
    out: Path,
    prefix: Path,
    selections: Sequence[str],
) -> None:
    # Resolve the selections first, so a bad one fails before anything is drawn.
    time_cells = _time_cells(data, selections)

    def add(caption: str, paths: list[Path]) -> None:
        report.figures[caption] = [prefix / p.name for p in paths]

    variants = report.variants if len(report.variants) <= MAX_FIGURE_VARIANTS else []
    for variant in variants:
        suffix = f"_{_slug(variant)}" if variant else ""
        where = f" ({variant})" if variant else ""
        cells = [row.cell for row in report.tables.cells if row.cell.variant == variant]
        for recombination in RECOMBINATIONS:
            # A parent-count plot needs at least two parent counts to draw a line.
            if len({c.parents for c in cells if c.recombination == recombination}) > 1:
                stem = f"parents_{recombination}{suffix}"
                figure = parent_count_figure(report.tables, recombination, variant)
                add(
                    f"Mean fitness and successful robots against parents, {recombination}"
                    f"{where} (Fig. {'8, 9' if recombination == 'trivial' else '10, 11'})",
                    save(figure, out, stem),
                )
        for factor, number in (("memory_genome", 4), ("recombination", 7)):
            # Grouped bars compare the two levels of a factor: skip one the variant holds fixed.
            if len({getattr(c, factor) for c in cells}) < 2:
                continue
            stem = f"bars_{factor}{suffix}"
            figure = grouped_bars_figure(report.tables, factor, variant)
            label = "Memory Genome" if factor == "memory_genome" else "Cross vs trivial"
            add(f"Final populations by {label}{where} (Fig. {number})", save(figure, out, stem))
    for cell in time_cells:
        series = fitness_series(storage, data.stored_of(cell))
        if not series:
            continue
        title = f"{cell.set_key.label}, p = {cell.parents}"
        stem = "fitness_" + _slug(
            f"{'mg' if cell.memory_genome else 'nomg'}_{cell.task}_{cell.recombination}_"
            f"p{cell.parents}_{cell.variant}"
        )
        add(
            f"Population fitness over time: {title} (Fig. 5, 6)",
            save(fitness_over_time_figure(series, title), out, stem),
        )


def _slug(text: str) -> str:
    keep = "".join(ch if ch.isalnum() else "_" for ch in text.lower())
    return "_".join(filter(None, keep.split("_")))
