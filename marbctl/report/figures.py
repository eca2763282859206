"""The paper's figures from an experiment's tables and snapshots (matplotlib, no display).

Figures are built on :class:`matplotlib.figure.Figure` directly, not through pyplot, so nothing
depends on a GUI backend or on global figure state; saving goes through the Agg canvas.

- :func:`parent_count_figure`: Fig. 8-11, mean fitness (negatives as 0) and successful robots per
  run against p, one line per Memory Genome x task, one figure per recombination operator;
- :func:`grouped_bars_figure`: Fig. 4 (Memory Genome vs none) and Fig. 7 (Cross vs trivial), the
  three indicators side by side with their 95 % intervals;
- :func:`fitness_over_time_figure`: Fig. 5/6, the population's mean fitness over a run for one
  cell, each seed faint and the mean over seeds bold, every point averaged over one period of
  record and evaporation phases.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Final

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from marbctl.engine.settings import Settings
from marbctl.report.tables import (
    RECOMBINATIONS,
    TASK_LABELS,
    TASKS,
    CellRow,
    SetRow,
    SuccessTables,
)

FORMATS = ("png", "svg")

#: The evaporation interval of a run that does not set it.
DEFAULT_T_EVAP: Final = int(Settings.model_fields["t_evap"].default)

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

    Successful robots per run carry the 95 % interval of the per-cell table (the bootstrap over
    runs of the robot share, times the robots per run); where a set is one of the paper's Table 2,
    its published share of successful robots (p >= 2 pooled, §5) is drawn as a thin line over
    p = 2..10 in the set's colour.

    Args:
        tables: the experiment's success tables.
        recombination: "trivial" or "cross".
        variant: which variant's cells to draw ("" for an experiment without one).
    """
    figure = Figure(figsize=(11, 4.6))
    fitness_axes, robots_axes = figure.subplots(1, 2)
    rows = [
        row
        for row in tables.cells
        if row.cell.recombination == recombination and row.cell.variant == variant
    ]
    sets = {_set_tuple(row): row for row in tables.sets if row.key.variant == variant}
    published_drawn = False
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
            per_run = np.array([_robots_per_run(row) for row in line])
            low, high = np.array([_robots_per_run_interval(row) for row in line]).T
            robots_axes.errorbar(
                ps,
                per_run,
                yerr=(per_run - low, high - per_run),
                color=colour,
                linestyle=style,
                marker=marker,
                capsize=3,
                label=label,
            )
            set_row = sets.get((memory_genome, task, recombination))
            if set_row is not None and set_row.published is not None:
                robots = line[0].summary.robots / line[0].summary.runs
                level = set_row.published[0] / 100 * robots
                robots_axes.hlines(
                    level, 2, 10, color=colour, linestyle=":", linewidth=1.2, alpha=0.8
                )
                robots_axes.text(
                    10.15,
                    level,
                    "MG" if memory_genome else "no MG",
                    color=colour,
                    fontsize="x-small",
                    va="center",
                )
                published_drawn = True
    figure.suptitle(f"Final populations against the number of parents ({recombination})")
    fitness_axes.set(xlabel="parents p", ylabel="mean fitness (negatives as 0)")
    robots_axes.set(xlabel="parents p", ylabel="successful robots per run (95 % interval)")
    for axes in (fitness_axes, robots_axes):
        axes.grid(alpha=0.3)
        axes.set_xticks(range(1, 11))
        axes.set_xlim(0.5, 10.9)
        axes.set_ylim(bottom=0)
    figure.tight_layout(rect=(0, 0.1, 1, 1))
    if robots_axes.lines:
        handles, labels = robots_axes.get_legend_handles_labels()
        if published_drawn:
            handles.append(Line2D([], [], color="gray", linestyle=":", linewidth=1.2))
            labels.append("published, the set's p >= 2 pooled (§5)")
        figure.legend(
            handles, labels, loc="lower center", ncol=min(3, len(labels)), fontsize="small"
        )
    return figure


def grouped_bars_figure(tables: SuccessTables, factor: str, variant: str = "") -> Figure:
    """Fig. 4 (``factor="memory_genome"``) or Fig. 7 (``factor="recombination"``).

    Three panels (successful runs %, successful robots %, mean fitness); in each, one group of two
    bars per combination of the other factors, dark with the factor (Memory Genome, Cross) and
    light without; rates carry their 95 % intervals. A set without a finished run has no bar but
    "no data" where its bar would stand.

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
        any_drawn = False
        for offset, rows, colour, name in (
            (-width / 2, sides[0], _DARK, names[0]),
            (width / 2, sides[1], _LIGHT, names[1]),
        ):
            # A set without a finished run gets no bar (a zero bar would read as a result).
            present = [(i, row) for i, row in enumerate(rows) if row and row.summary.runs > 0]
            drawn = [i for i, _ in present]
            any_drawn = any_drawn or bool(drawn)
            values, errors = [], []
            for _, row in present:
                value, low, high = _indicator(row, indicator)
                values.append(value)
                errors.append((value - low, high - value))
            error = np.array(errors).T if indicator != "fitness" and drawn else None
            axes.bar(
                x[drawn] + offset,
                values,
                width,
                color=colour,
                label=name,
                yerr=error,
                capsize=3,
                edgecolor="black",
                linewidth=0.5,
            )
            for i in sorted(set(range(len(rows))) - set(drawn)):
                axes.text(
                    x[i] + offset,
                    0.02,
                    "no data",
                    transform=axes.get_xaxis_transform(),
                    rotation=90,
                    ha="center",
                    va="bottom",
                    fontsize="x-small",
                    color="gray",
                )
        if indicator == "fitness":
            axes.set_ylim(bottom=0, top=None if any_drawn else 1)
        else:
            axes.set_ylim(0, 105)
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


def phase_period(record_interval: int, t_evap: int) -> int:
    """Cycles after which records meet the evaporation at the same phase again: their lcm."""
    return math.lcm(record_interval, t_evap)


def fitness_point_description(record_interval: int, t_evap: int = DEFAULT_T_EVAP) -> str:
    """What one point of :func:`fitness_over_time_figure` is, for its caption."""
    period = phase_period(record_interval, t_evap)
    records = period // record_interval
    if records == 1:
        return (
            f"each point is one record (every {record_interval:,} cycles, all at the same phase "
            f"of the evaporation every {t_evap:,})"
        )
    return (
        f"each point is the mean of the {records} records (every {record_interval:,} cycles) in "
        f"the {period:,} cycles up to it: records fall at {records} phases of the evaporation "
        f"every {t_evap:,} cycles, and over {period:,} cycles each phase counts once"
    )


def phase_mean(
    cycles: np.ndarray, values: np.ndarray, t_evap: int
) -> tuple[np.ndarray, np.ndarray]:
    """A series' moving mean over one period of record and evaporation phases.

    The fitness halves every ``t_evap`` cycles and grows between, so records taken every
    ``record_interval`` cycles (the greatest common divisor of the recorded cycles) sample a
    sawtooth at a phase that shifts from record to record: their raw curve shows the phase, not
    the population. The mean of the records in the ``lcm(record_interval, t_evap)`` cycles up to
    each record weighs every phase once.

    Args:
        cycles: recorded cycles, increasing, shape (records,).
        values: the value at each, shape (records,).
        t_evap: cycles between evaporations.

    Returns:
        The cycles whose period is fully recorded and the mean over it, both shape (points,).
    """
    cycles = np.asarray(cycles, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    if len(cycles) == 0:
        return cycles, values
    interval = int(np.gcd.reduce(cycles))
    period = phase_period(interval, t_evap)
    needed = period // interval
    points, means = [], []
    for c in cycles:
        inside = (cycles > c - period) & (cycles <= c)
        if c >= period and np.count_nonzero(inside) == needed:
            points.append(c)
            means.append(values[inside].mean())
    return np.array(points, dtype=np.int64), np.array(means, dtype=np.float64)


def fitness_over_time_figure(
    series: Mapping[int, tuple[np.ndarray, np.ndarray]],
    title: str,
    t_evap: int = DEFAULT_T_EVAP,
) -> Figure:
    """Fig. 5/6: the population's mean fitness over the run, each seed faint, the mean bold.

    Each seed's records are first averaged over one period of record and evaporation phases
    (:func:`phase_mean`), so the curve shows the population and not the phase at which a record
    fell; the figure says so under its axes (:func:`fitness_point_description`).

    Args:
        series: per seed, (cycles, mean fitness) arrays of shape (records,), cycles increasing.
            The bold mean at each cycle is over the seeds that have a point there, so series of
            different lengths (another ``record_interval``, a shorter run) still combine.
        title: the figure's title (the cell).
        t_evap: the runs' cycles between evaporations.
    """
    figure = Figure(figsize=(8, 4.4))
    axes = figure.subplots()
    smoothed = {seed: phase_mean(c, v, t_evap) for seed, (c, v) in series.items()}
    smoothed = {seed: cv for seed, cv in smoothed.items() if len(cv[0])}
    for cycles, values in smoothed.values():
        axes.plot(cycles, values, color=_DARK, alpha=0.2, linewidth=0.8)
    if smoothed:
        all_cycles = np.unique(np.concatenate([c for c, _ in smoothed.values()]))
        stacked = np.full((len(smoothed), len(all_cycles)), np.nan)
        for i, (cycles, values) in enumerate(smoothed.values()):
            stacked[i, np.searchsorted(all_cycles, cycles)] = values
        counts = np.sum(~np.isnan(stacked), axis=0)
        mean = np.nansum(stacked, axis=0) / np.maximum(counts, 1)
        axes.plot(
            all_cycles, mean, color="black", linewidth=2.0, label=f"mean over {len(smoothed)} seeds"
        )
        axes.legend(fontsize="small")
        intervals = {int(np.gcd.reduce(c)) for c, _ in series.values() if len(c)}
        notes = [fitness_point_description(i, t_evap) for i in sorted(intervals)]
        figure.text(0.01, 0.01, "; ".join(notes).capitalize() + ".", fontsize="small", wrap=True)
    else:
        axes.text(0.5, 0.5, "no data", transform=axes.transAxes, ha="center", va="center")
    axes.set(xlabel="cycle", ylabel="population mean fitness (negatives as 0)", title=title)
    axes.grid(alpha=0.3)
    figure.tight_layout(rect=(0, 0.07, 1, 1))
    return figure


def _robots_per_run(row: CellRow) -> float:
    return row.summary.successful_robots / row.summary.runs


def _robots_per_run_interval(row: CellRow) -> tuple[float, float]:
    """The robot share's interval in robots per run (the share times the robots per run)."""
    robots = row.summary.robots / row.summary.runs
    rate = row.summary.robot_rate
    return (rate.low * robots, rate.high * robots)


def _set_tuple(row: SetRow) -> tuple[bool, str, str]:
    return (row.key.memory_genome, row.key.task, row.key.recombination)


def _indicator(row: SetRow, indicator: str) -> tuple[float, float, float]:
    if indicator == "fitness":
        value = row.summary.mean_fitness
        return (value, value, value)
    rate = row.summary.run_rate if indicator == "runs" else row.summary.robot_rate
    return (100 * rate.estimate, 100 * rate.low, 100 * rate.high)
