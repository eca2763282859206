"""The paper's figures from an experiment's tables and snapshots (matplotlib, no display).

Figures are built on :class:`matplotlib.figure.Figure` directly, not through pyplot, so nothing
depends on a GUI backend or on global figure state; saving goes through the Agg canvas.

- :func:`parent_count_figure`: Fig. 8-11, mean fitness (negatives as 0) and successful robots per
  run against p, one line per Memory Genome x task, one figure per recombination operator;
- :func:`grouped_bars_figure`: Fig. 4 (Memory Genome vs none) and Fig. 7 (Cross vs trivial), the
  three indicators side by side with their 95 % intervals;
- :func:`fitness_over_time_figure`: Fig. 5/6, the population's mean fitness over a run for one
  cell, each seed faint and the mean over seeds bold.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from marbctl.report.tables import (
    RECOMBINATIONS,
    TASK_LABELS,
    TASKS,
    CellRow,
    SetRow,
    SuccessTables,
)

FORMATS = ("png", "svg")

# Dark for the factor the figure is about, light for its absence, as in the paper's bars.
_DARK, _LIGHT = "#2b5c8a", "#9cc3e4"
_SHORT_TASKS = {"collision_avoidance": "Coll. Avoid.", "gate_passing": "Gate Pass."}
_LINE_STYLES = {
    (True, "collision_avoidance"): ("#1f77b4", "-", "o"),
    (False, "collision_avoidance"): ("#1f77b4", "--", "s"),
    (True, "gate_passing"): ("#d62728", "-", "^"),
    (False, "gate_passing"): ("#d62728", "--", "v"),
}


def save(
    figure: Figure, directory: Path, stem: str, formats: Sequence[str] = FORMATS
) -> list[Path]:
    """Write ``figure`` as ``directory/stem.<format>`` for each format; returns the paths."""
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = directory / f"{stem}.{fmt}"
        # A fixed date and a fixed salt for the ids of clip paths keep SVG output byte-stable
        # between runs of the same report, so regenerated results diff only where data changed.
        metadata = {"Date": None} if fmt == "svg" else {}
        with matplotlib.rc_context({"svg.hashsalt": "marbctl"}):
            figure.savefig(path, format=fmt, dpi=120, bbox_inches="tight", metadata=metadata)
        paths.append(path)
    return paths


def parent_count_figure(tables: SuccessTables, recombination: str, variant: str = "") -> Figure:
    """Fig. 8/9 (trivial) or 10/11 (cross): fitness and successful robots against parents.

    Args:
        tables: the experiment's success tables.
        recombination: "trivial" or "cross".
        variant: which variant's cells to draw ("" for an experiment without one).
    """
    figure = Figure(figsize=(10, 4))
    fitness_axes, robots_axes = figure.subplots(1, 2)
    rows = [
        row
        for row in tables.cells
        if row.cell.recombination == recombination and row.cell.variant == variant
    ]
    for task in TASKS:
        for memory_genome in (True, False):
            line = sorted(
                (
                    row
                    for row in rows
                    if row.cell.task == task
                    and row.cell.memory_genome == memory_genome
                    and row.summary.runs > 0
                ),
                key=lambda row: row.cell.parents,
            )
            if not line:
                continue
            colour, style, marker = _LINE_STYLES[(memory_genome, task)]
            label = f"{TASK_LABELS[task]}, {'MG' if memory_genome else 'no MG'}"
            ps = [row.cell.parents for row in line]
            fitness_axes.plot(
                ps,
                [row.summary.mean_fitness for row in line],
                color=colour,
                linestyle=style,
                marker=marker,
                label=label,
            )
            robots_axes.plot(
                ps,
                [_robots_per_run(row) for row in line],
                color=colour,
                linestyle=style,
                marker=marker,
                label=label,
            )
    figure.suptitle(f"Final populations against the number of parents ({recombination})")
    fitness_axes.set(xlabel="parents p", ylabel="mean fitness (negatives as 0)")
    robots_axes.set(xlabel="parents p", ylabel="successful robots per run")
    for axes in (fitness_axes, robots_axes):
        axes.grid(alpha=0.3)
        axes.set_xticks(range(1, 11))
    if robots_axes.lines:
        robots_axes.legend(fontsize="small")
    figure.tight_layout()
    return figure


def grouped_bars_figure(tables: SuccessTables, factor: str, variant: str = "") -> Figure:
    """Fig. 4 (``factor="memory_genome"``) or Fig. 7 (``factor="recombination"``).

    Three panels (successful runs %, successful robots %, mean fitness); in each, one group of two
    bars per combination of the other factors, dark with the factor (Memory Genome, Cross) and
    light without; rates carry their 95 % intervals.

    Raises:
        ValueError: ``factor`` is neither "memory_genome" nor "recombination".
    """
    if factor not in ("memory_genome", "recombination"):
        raise ValueError(f"expected factor 'memory_genome' or 'recombination', got {factor!r}")
    sets = {_set_tuple(row): row for row in tables.sets if row.key.variant == variant}
    groups: list[tuple[str, SetRow | None, SetRow | None]] = []
    if factor == "memory_genome":
        for recombination in RECOMBINATIONS:
            for task in TASKS:
                groups.append(
                    (
                        f"{_SHORT_TASKS[task]}\n{recombination}",
                        sets.get((True, task, recombination)),
                        sets.get((False, task, recombination)),
                    )
                )
        names = ("with Memory Genome", "without Memory Genome")
    else:
        for memory_genome in (True, False):
            for task in TASKS:
                groups.append(
                    (
                        f"{_SHORT_TASKS[task]}\n{'MG' if memory_genome else 'no MG'}",
                        sets.get((memory_genome, task, "cross")),
                        sets.get((memory_genome, task, "trivial")),
                    )
                )
        names = ("Cross", "trivial reproduction")
    figure = Figure(figsize=(13, 4))
    panels = figure.subplots(1, 3)
    x = np.arange(len(groups))
    width = 0.38
    for axes, indicator in zip(panels, ("runs", "robots", "fitness"), strict=True):
        sides = ([group[1] for group in groups], [group[2] for group in groups])
        for offset, rows, colour, name in (
            (-width / 2, sides[0], _DARK, names[0]),
            (width / 2, sides[1], _LIGHT, names[1]),
        ):
            values, errors = [], []
            for row in rows:
                value, low, high = _indicator(row, indicator)
                values.append(value)
                errors.append((value - low, high - value))
            error = np.array(errors).T if indicator != "fitness" else None
            axes.bar(
                x + offset,
                values,
                width,
                color=colour,
                label=name,
                yerr=error,
                capsize=3,
                edgecolor="black",
                linewidth=0.5,
            )
        axes.set_xticks(x, [group[0] for group in groups], fontsize="small")
        axes.set_ylabel(
            {
                "runs": "successful runs %",
                "robots": "successful robots %",
                "fitness": "mean fitness (negatives as 0)",
            }[indicator]
        )
        axes.grid(axis="y", alpha=0.3)
    figure.suptitle("Final populations, p >= 2: " + " vs ".join(names))
    figure.tight_layout()
    figure.legend(
        *panels[0].get_legend_handles_labels(),
        loc="upper center",
        ncol=2,
        bbox_to_anchor=(0.5, 0.0),
        fontsize="small",
    )
    return figure


def fitness_over_time_figure(
    series: Mapping[int, tuple[np.ndarray, np.ndarray]], title: str
) -> Figure:
    """Fig. 5/6: the population's mean fitness over the run, each seed faint, the mean bold.

    Args:
        series: per seed, (cycles, mean fitness) arrays of shape (records,), cycles increasing.
            The bold mean at each cycle is over the seeds that recorded that cycle, so series of
            different lengths (another ``record_interval``, a shorter run) still combine.
        title: the figure's title (the cell).
    """
    figure = Figure(figsize=(8, 4))
    axes = figure.subplots()
    all_cycles = np.unique(np.concatenate([c for c, _ in series.values()])) if series else None
    for cycles, values in series.values():
        axes.plot(cycles, values, color=_DARK, alpha=0.2, linewidth=0.8)
    if all_cycles is not None and len(all_cycles):
        stacked = np.full((len(series), len(all_cycles)), np.nan)
        for i, (cycles, values) in enumerate(series.values()):
            stacked[i, np.searchsorted(all_cycles, cycles)] = values
        counts = np.sum(~np.isnan(stacked), axis=0)
        mean = np.nansum(stacked, axis=0) / np.maximum(counts, 1)
        axes.plot(
            all_cycles, mean, color="black", linewidth=2.0, label=f"mean over {len(series)} seeds"
        )
        axes.legend(fontsize="small")
    axes.set(xlabel="cycle", ylabel="population mean fitness (negatives as 0)", title=title)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    return figure


def _robots_per_run(row: CellRow) -> float:
    return row.summary.successful_robots / row.summary.runs


def _set_tuple(row: SetRow) -> tuple[bool, str, str]:
    return (row.key.memory_genome, row.key.task, row.key.recombination)


def _indicator(row: SetRow | None, indicator: str) -> tuple[float, float, float]:
    if row is None or row.summary.runs == 0:
        return (0.0, 0.0, 0.0)
    if indicator == "fitness":
        value = row.summary.mean_fitness
        return (value, value, value)
    rate = row.summary.run_rate if indicator == "runs" else row.summary.robot_rate
    return (100 * rate.estimate, 100 * rate.low, 100 * rate.high)
