"""A whole report: tables, findings, behaviour groups and figures, as text, Markdown, JSON or CSV.

:func:`build_report` is pure (records in, a :class:`Report` out); the renderers turn a report
into a rich terminal view, a Markdown document with the figures embedded, a JSON document or the
per-cell CSV for other tools.
"""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from marbctl.report.findings import Finding, Verdict, findings
from marbctl.report.groups import DEFAULT_RULE, GROUP_LABELS, Group
from marbctl.report.tables import (
    PUBLISHED_OVERALL,
    CellKey,
    EffectRow,
    Proportion,
    ReportRun,
    SetKey,
    SuccessTables,
    Summary,
    Traffic,
    published_positive_share,
    success_tables,
)
from marbctl.store.queries import Activity

#: Per-cell columns of the CSV and of the JSON "cells" list, in order.
CELL_COLUMNS = (
    "variant",
    "set",
    "memory_genome",
    "task",
    "recombination",
    "parents",
    "runs_total",
    "runs",
    "successful_runs",
    "run_pct",
    "run_low",
    "run_high",
    "robots",
    "successful_robots",
    "robot_pct",
    "robot_low",
    "robot_high",
    "mean_fitness",
    "moving_pct",
    "blocked_pct",
    "collisions_per_1000",
    *(f"group_{g.value}" for g in Group),
    "successful_moving_pct",
    "successful_blocked_pct",
    "positive_in_successful_pct",
    "positive_in_successful_low",
    "positive_in_successful_high",
    "paper_positive_in_successful_pct",
    "failed_runs",
    "failed_never_positive",
    "failed_lost_positive",
    "discovery_q1",
    "discovery_median",
    "discovery_q3",
    "never_positive_pct",
    "matings_per_robot",
    "matings_per_1000_cycles",
    "genome_kb_per_robot",
    "genome_kb_per_successful_robot",
)


@dataclass(frozen=True)
class Report:
    """One experiment's report.

    Attributes:
        name: the experiment's name.
        description: its description.
        settings: the settings with the same value in every run (the values of docs/spec.md's
            decisions included), none of the grid's.
        grid: the varied settings and their values.
        tables: the success tables.
        findings: per variant ("" for none), the paper's four findings on its runs.
        groups: per cell, the count of final robots in each behaviour group (cells of finished
            runs only).
        activity: per cell, what its robots did over the last cycles of each finished run (the
            exploit guard: moving share, blocked share and collision rate).
        successful_activity: the same for the successful robots alone (final fitness > 0).
        figures: caption -> paths of the figure's files, relative to the report's directory.
    """

    name: str
    description: str
    settings: Mapping[str, Any]
    grid: Mapping[str, list[Any]]
    tables: SuccessTables
    findings: dict[str, list[Finding]]
    groups: dict[CellKey, dict[Group, int]] = field(default_factory=dict)
    activity: dict[CellKey, Activity] = field(default_factory=dict)
    successful_activity: dict[CellKey, Activity] = field(default_factory=dict)
    figures: dict[str, list[Path]] = field(default_factory=dict)

    @property
    def variants(self) -> list[str]:
        """The variants, in the order of the tables."""
        return list(dict.fromkeys(row.key.variant for row in self.tables.sets)) or [""]

    def effect_activity(self, row: EffectRow, successful: bool = False) -> Activity:
        """The exploit guard's counts pooled like an effect row: its variants, p >= 2 (the
        successful robots' alone if ``successful``)."""
        activity = self.successful_activity if successful else self.activity
        total = Activity()
        for cell, active in activity.items():
            if cell.variant in row.variants and cell.parents >= 2:
                total = total + active
        return total

    def set_activity(self, key: SetKey | None, successful: bool = False) -> Activity:
        """The exploit guard's counts of a set (None: every set) pooled over p >= 2."""
        activity = self.successful_activity if successful else self.activity
        total = Activity()
        for cell, active in activity.items():
            if (key is None or cell.set_key == key) and cell.parents >= 2:
                total = total + active
        return total

    def set_groups(self, key: SetKey) -> dict[Group, int]:
        """Group counts of a set pooled over p >= 2."""
        total = dict.fromkeys(Group, 0)
        for cell, counts in self.groups.items():
            if cell.set_key == key and cell.parents >= 2:
                for g, n in counts.items():
                    total[g] += n
        return total


def build_report(
    name: str,
    description: str,
    settings: Mapping[str, Any],
    grid: Mapping[str, list[Any]],
    runs: Iterable[ReportRun],
    groups: Mapping[CellKey, Mapping[Group, int]] | None = None,
    activity: Mapping[CellKey, Activity] | None = None,
    successful_activity: Mapping[CellKey, Activity] | None = None,
) -> Report:
    """Tables and findings of an experiment's runs (finished or not).

    ``settings`` are those with one value in every run; the grid's keys are left out of them
    (listed as varied with their values, even a list of one).
    """
    all_runs = list(runs)
    by_variant: dict[str, list[ReportRun]] = defaultdict(list)
    for run in all_runs:
        by_variant[run.variant].append(run)
    return Report(
        name=name,
        description=description,
        settings={k: v for k, v in settings.items() if k not in grid},
        grid=dict(grid),
        tables=success_tables(all_runs),
        findings={v: findings(rs) for v, rs in sorted(by_variant.items())},
        groups={c: dict(g) for c, g in (groups or {}).items()},
        activity=dict(activity or {}),
        successful_activity=dict(successful_activity or {}),
    )


# Plain data ------------------------------------------------------------------------------------


def _num(value: float, digits: int = 2) -> float | None:
    return None if math.isnan(value) else round(value, digits)


def _known(value: float | None, digits: int) -> float | None:
    """A figure that may be unrecorded (None) or undefined (NaN), both None in JSON."""
    return None if value is None else _num(value, digits)


def _traffic_dict(t: Traffic) -> dict[str, Any]:
    return {
        "matings_per_robot": _known(t.matings_per_robot, 2),
        "matings_per_1000_cycles": _known(t.matings_per_1000, 3),
        "genome_kb_per_robot": _known(t.kb_per_robot, 3),
        "genome_kb_per_successful_robot": _known(t.kb_per_successful_robot, 3),
    }


def _pct(p: Proportion) -> tuple[float | None, float | None, float | None]:
    return (_num(100 * p.estimate), _num(100 * p.low), _num(100 * p.high))


def cell_rows(report: Report) -> list[dict[str, Any]]:
    """The per-cell numbers as dicts with the keys of :data:`CELL_COLUMNS`."""
    rows = []
    for row in report.tables.cells:
        cell, s = row.cell, row.summary
        counts = report.groups.get(cell, {})
        active = report.activity.get(cell, Activity())
        good = report.successful_activity.get(cell, Activity())
        d = s.discovery
        paper = published_positive_share(cell.set_key.published)
        rows.append(
            {
                "variant": cell.variant,
                "set": cell.set_key.paper_set,
                "memory_genome": cell.memory_genome,
                "task": cell.task,
                "recombination": cell.recombination,
                "parents": cell.parents,
                "runs_total": s.runs_total,
                "runs": s.runs,
                "successful_runs": s.successful_runs,
                **dict(zip(("run_pct", "run_low", "run_high"), _pct(s.run_rate), strict=True)),
                "robots": s.robots,
                "successful_robots": s.successful_robots,
                **dict(
                    zip(("robot_pct", "robot_low", "robot_high"), _pct(s.robot_rate), strict=True)
                ),
                "mean_fitness": _num(s.mean_fitness, 4),
                "moving_pct": _num(100 * active.moving_share, 1),
                "blocked_pct": _num(100 * active.blocked_share, 1),
                "collisions_per_1000": _num(active.collisions_per_1000, 2),
                **{f"group_{g.value}": counts.get(g, 0) if counts else None for g in Group},
                "successful_moving_pct": _num(100 * good.moving_share, 1),
                "successful_blocked_pct": _num(100 * good.blocked_share, 1),
                **dict(
                    zip(
                        (
                            "positive_in_successful_pct",
                            "positive_in_successful_low",
                            "positive_in_successful_high",
                        ),
                        _pct(s.positive_in_successful),
                        strict=True,
                    )
                ),
                "paper_positive_in_successful_pct": None if paper is None else _num(paper, 1),
                "failed_runs": d.failed,
                "failed_never_positive": d.failed_never,
                "failed_lost_positive": d.failed_lost,
                **dict(
                    zip(
                        ("discovery_q1", "discovery_median", "discovery_q3"),
                        d.quartiles,
                        strict=True,
                    )
                ),
                "never_positive_pct": _num(100 * d.never.estimate, 1),
                **_traffic_dict(s.traffic),
            }
        )
    return rows


def _summary_dict(s: Summary) -> dict[str, Any]:
    return {
        "runs_total": s.runs_total,
        "runs": s.runs,
        "successful_runs": s.successful_runs,
        "run_pct": _pct(s.run_rate),
        "robots": s.robots,
        "successful_robots": s.successful_robots,
        "robot_pct": _pct(s.robot_rate),
        "mean_fitness": _num(s.mean_fitness, 4),
        "positive_in_successful_pct": _pct(s.positive_in_successful),
        "failed_runs": s.discovery.failed,
        "failed_never_positive": s.discovery.failed_never,
        "failed_lost_positive": s.discovery.failed_lost,
        "discovery_cycles": list(s.discovery.quartiles),
        "never_positive_pct": _pct(s.discovery.never),
        **_traffic_dict(s.traffic),
    }


def _guard_dict(all_robots: Activity, successful: Activity) -> dict[str, Any]:
    return {
        "moving_pct": _num(100 * all_robots.moving_share, 1),
        "blocked_pct": _num(100 * all_robots.blocked_share, 1),
        "successful_moving_pct": _num(100 * successful.moving_share, 1),
        "successful_blocked_pct": _num(100 * successful.blocked_share, 1),
    }


def to_json(report: Report) -> dict[str, Any]:
    """The report as JSON types: progress, per-cell and per-set numbers, findings, figures."""
    done, total = report.tables.progress
    sets = []
    for row in report.tables.sets:
        diff = row.differences
        paper = published_positive_share(row.published)
        share = row.summary.positive_in_successful
        sets.append(
            {
                "variant": row.key.variant,
                "set": row.key.paper_set,
                "memory_genome": row.key.memory_genome,
                "task": row.key.task,
                "recombination": row.key.recombination,
                **_summary_dict(row.summary),
                "published_robot_pct": row.published[0] if row.published else None,
                "published_run_pct": row.published[1] if row.published else None,
                "difference_robot_pct": _num(diff[0]) if diff else None,
                "difference_run_pct": _num(diff[1]) if diff else None,
                "paper_positive_in_successful_pct": None if paper is None else _num(paper, 1),
                "difference_positive_in_successful_pct": (
                    None
                    if paper is None or share.trials == 0
                    else _num(100 * share.estimate - paper, 1)
                ),
                **_guard_dict(
                    report.set_activity(row.key), report.set_activity(row.key, successful=True)
                ),
                "groups": {g.value: n for g, n in report.set_groups(row.key).items()},
            }
        )
    overall_diff = report.tables.overall_differences
    return {
        "experiment": report.name,
        "description": report.description,
        "progress": {"finished": done, "runs": total},
        "comparability": comparability_note(report) or None,
        "paper_design": report.tables.paper_design,
        "settings": dict(report.settings),
        "grid": dict(report.grid),
        "cells": cell_rows(report),
        "sets": sets,
        "effects": [
            {
                "setting": row.key,
                "value": row.value,
                **_summary_dict(row.summary),
                **_guard_dict(report.effect_activity(row), report.effect_activity(row, True)),
            }
            for row in report.tables.effects
        ],
        "overall": {
            **_summary_dict(report.tables.overall),
            **_guard_dict(report.set_activity(None), report.set_activity(None, successful=True)),
            "published_robot_pct": PUBLISHED_OVERALL[0] if report.tables.paper_design else None,
            "published_run_pct": PUBLISHED_OVERALL[1] if report.tables.paper_design else None,
            "difference_robot_pct": _num(overall_diff[0]) if overall_diff else None,
            "difference_run_pct": _num(overall_diff[1]) if overall_diff else None,
        },
        "findings": {
            variant: [
                {
                    "number": f.number,
                    "claim": f.claim,
                    "verdict": f.verdict.value,
                    "summary": f.summary,
                    "comparisons": [c.describe() for c in f.comparisons],
                    "details": list(f.details),
                }
                for f in fs
            ]
            for variant, fs in report.findings.items()
        },
        "figures": {caption: [str(p) for p in paths] for caption, paths in report.figures.items()},
    }


def to_csv(report: Report) -> str:
    """The per-cell numbers as CSV with a header row (:data:`CELL_COLUMNS`)."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CELL_COLUMNS, lineterminator="\n")
    writer.writeheader()
    for row in cell_rows(report):
        writer.writerow({k: "" if v is None else v for k, v in row.items()})
    return buffer.getvalue()


# Markdown and terminal -------------------------------------------------------------------------


def _progress_line(report: Report) -> str:
    done, total = report.tables.progress
    share = 100.0 * done / total if total else 0.0
    line = f"{done} of {total} runs finished ({share:.1f} %)."
    if done < total:
        line += " The experiment is not finished: every number covers the finished runs only."
    return line


#: The paper's swarm size and run length (§4); other values make its figures a loose reference.
PAPER_SCALE = {"robots": 26, "cycles": 80_000}


def comparability_note(report: Report) -> str:
    """A warning when the runs differ from the paper's in swarm size or run length, else ""."""
    differing = [
        f"{report.settings[k]} {k}"
        for k, v in PAPER_SCALE.items()
        if k in report.settings and report.settings[k] != v and k not in report.grid
    ]
    differing += [f"varied {k}" for k in PAPER_SCALE if k in report.grid]
    if not differing:
        return ""
    return (
        f"These runs use {' and '.join(differing)} where the paper has 26 robots and 80,000 "
        "cycles: its published figures are a reference, not a like-for-like comparison."
    )


def _fitness(value: float) -> str:
    return "-" if math.isnan(value) else f"{value:.2f}"


def _diff(value: float | None) -> str:
    return "" if value is None else f"{value:+.1f}"


def _set_cells(report: Report) -> list[list[str]]:
    rows = []
    for row in report.tables.sets:
        s, key, diff = row.summary, row.key, row.differences
        published = row.published
        rows.append(
            [
                str(key.paper_set or ""),
                key.label,
                f"{s.runs}/{s.runs_total}",
                s.run_rate.percent(),
                s.robot_rate.percent(),
                _fitness(s.mean_fitness),
                f"{published[1]:.1f}" if published else "",
                f"{published[0]:.1f}" if published else "",
                _diff(diff[1] if diff else None),
                _diff(diff[0] if diff else None),
            ]
        )
    overall = report.tables.overall
    overall_diff = report.tables.overall_differences
    paper = report.tables.paper_design
    rows.append(
        [
            "",
            "all sets",
            f"{overall.runs}/{overall.runs_total}",
            overall.run_rate.percent(),
            overall.robot_rate.percent(),
            _fitness(overall.mean_fitness),
            f"{PUBLISHED_OVERALL[1]:.1f}" if paper else "",
            f"{PUBLISHED_OVERALL[0]:.1f}" if paper else "",
            _diff(overall_diff[1] if overall_diff else None),
            _diff(overall_diff[0] if overall_diff else None),
        ]
    )
    return rows


SET_HEADER = [
    "set",
    "Memory Genome, task, recombination",
    "runs",
    "successful runs %",
    "successful robots %",
    "mean fitness",
    "paper runs %",
    "paper robots %",
    "Δ runs",
    "Δ robots",
]

EFFECT_HEADER = [
    "setting",
    "value",
    "runs",
    "successful runs %",
    "successful robots %",
    "mean fitness",
    "moving %",
    "blocked %",
    "positive robots in a successful run %",
    "failed runs: never positive / lost",
    "successful robots moving %",
    "successful robots blocked %",
]

EFFECTS_NOTE = (
    "Each value of a varied setting pooled over every other setting of the grid and p >= 2: in a "
    "factorial screening, the setting's main effect. Moving and blocked % as in the per-cell "
    "table, for all robots and for the successful ones alone; positive robots in a successful run "
    "and failed runs as in the per-set table."
)


def _effect_cells(report: Report) -> list[list[str]]:
    rows = []
    for row in report.tables.effects:
        s = row.summary
        good = report.effect_activity(row, successful=True)
        rows.append(
            [
                row.key,
                row.value,
                *_summary_cells(s, report.effect_activity(row)),
                s.positive_in_successful.percent(),
                f"{s.discovery.failed_never} / {s.discovery.failed_lost}",
                _share(good.moving_share),
                _share(good.blocked_share),
            ]
        )
    return rows


def _summary_cells(s: Summary, active: Activity) -> list[str]:
    """The columns a cell's row and a setting's row share: runs, both rates, mean fitness and
    the exploit guard's moving and blocked shares."""
    return [
        f"{s.runs}/{s.runs_total}",
        s.run_rate.percent(),
        s.robot_rate.percent(),
        _fitness(s.mean_fitness),
        _share(active.moving_share),
        _share(active.blocked_share),
    ]


CELL_HEADER = [
    "set",
    "p",
    "runs",
    "successful runs %",
    "successful robots %",
    "mean fitness",
    "moving %",
    "blocked %",
    "collisions / 1000 cycles",
    *(GROUP_LABELS[g] for g in Group),
]


def _cell_cells(report: Report) -> list[list[str]]:
    rows = []
    for row in report.tables.cells:
        s, cell = row.summary, row.cell
        counts = report.groups.get(cell)
        active = report.activity.get(cell, Activity())
        rows.append(
            [
                cell.set_key.label,
                str(cell.parents),
                *_summary_cells(s, active),
                _rate(active.collisions_per_1000),
                *((str(counts.get(g, 0)) for g in Group) if counts else ("",) * len(Group)),
            ]
        )
    return rows


# Inside the runs: the share positive in successful runs, failures, discovery, the guard ---------

LABEL = "Memory Genome, task, recombination"

INSIDE_HEADER = [
    "set",
    LABEL,
    "successful runs",
    "positive robots in a successful run %",
    "paper %",
    "Δ",
    "failed runs",
    "never had a positive robot",
    "had one and lost it",
]

INSIDE_NOTE = (
    "Positive robots in a successful run: the share of robots with final fitness > 0 among the "
    "robots of the successful runs (95 % bootstrap over those runs); the paper's is its robots % "
    "over its runs %, Δ ours minus the paper's in points. A failed run never had a positive robot "
    "when none of its records shows one, and had one and lost it otherwise (records every "
    "record_interval cycles)."
)

DISCOVERY_HEADER = [
    "set",
    LABEL,
    "runs",
    "first positive robot by cycle: 25 % of runs",
    "50 %",
    "75 %",
    "never had one %",
]

DISCOVERY_NOTE = (
    "Discovery: the first recorded cycle at which a run has a robot with fitness > 0. A column "
    "gives the cycle by which that share of the runs had one; 'never' where the share is reached "
    "only with runs that never had one, whose share is the last column (95 % Wilson interval)."
)

GUARD_HEADER = [
    "set",
    LABEL,
    "robots moving %",
    "robots blocked %",
    "successful robots",
    "their moving %",
    "their blocked %",
]

GUARD_NOTE = (
    "The exploit guard of the per-cell table for all robots and for the successful robots alone "
    f"(final fitness > 0): the share of their last {DEFAULT_RULE.window:,} cycles in which they "
    "moved, and in which their step was blocked."
)

CELL_INSIDE_HEADER = [
    "set",
    "p",
    "successful runs",
    "positive robots in a successful run %",
    "paper %",
    "failed runs",
    "never positive",
    "lost",
    "discovery: 25 %",
    "50 %",
    "75 %",
    "never %",
    "successful robots moving %",
    "successful robots blocked %",
]


def _cycle(value: int | None) -> str:
    return "never" if value is None else f"{value:,}"


def _points(value: float | None) -> str:
    return "" if value is None else f"{value:.1f}"


def _inside_cells(s: Summary, paper: float | None) -> list[str]:
    share = s.positive_in_successful
    difference = _diff(100 * share.estimate - paper) if paper is not None and share.trials else ""
    d = s.discovery
    return [
        f"{s.successful_runs}/{s.runs}",
        share.percent(),
        _points(paper),
        difference,
        str(d.failed),
        str(d.failed_never),
        str(d.failed_lost),
    ]


def _discovery_cells(s: Summary) -> list[str]:
    d = s.discovery
    if d.runs == 0:
        return ["0", *("-" for _ in d.quartiles), "-"]
    return [str(d.runs), *(_cycle(q) for q in d.quartiles), d.never.percent()]


def _set_rows(report: Report) -> list[tuple[str, str, Summary, SetKey | None]]:
    rows: list[tuple[str, str, Summary, SetKey | None]] = [
        (str(row.key.paper_set or ""), row.key.label, row.summary, row.key)
        for row in report.tables.sets
    ]
    rows.append(("", "all sets", report.tables.overall, None))
    return rows


def _inside_set_cells(report: Report) -> list[list[str]]:
    return [
        [number, label, *_inside_cells(s, published_positive_share(_published(report, key)))]
        for number, label, s, key in _set_rows(report)
    ]


def _published(report: Report, key: SetKey | None) -> tuple[float, float] | None:
    if key is None:
        return PUBLISHED_OVERALL if report.tables.paper_design else None
    return key.published


def _discovery_set_cells(report: Report) -> list[list[str]]:
    return [[n, label, *_discovery_cells(s)] for n, label, s, _ in _set_rows(report)]


def _guard_set_cells(report: Report) -> list[list[str]]:
    rows = []
    for number, label, s, key in _set_rows(report):
        active = report.set_activity(key)
        good = report.set_activity(key, successful=True)
        rows.append(
            [
                number,
                label,
                _share(active.moving_share),
                _share(active.blocked_share),
                str(s.successful_robots),
                _share(good.moving_share),
                _share(good.blocked_share),
            ]
        )
    return rows


def _inside_cell_cells(report: Report) -> list[list[str]]:
    rows = []
    for row in report.tables.cells:
        s, cell = row.summary, row.cell
        good = report.successful_activity.get(cell, Activity())
        d = s.discovery
        rows.append(
            [
                cell.set_key.label,
                str(cell.parents),
                f"{s.successful_runs}/{s.runs}",
                s.positive_in_successful.percent(),
                _points(published_positive_share(cell.set_key.published)),
                str(d.failed),
                str(d.failed_never),
                str(d.failed_lost),
                *_discovery_cells(s)[1:],
                _share(good.moving_share),
                _share(good.blocked_share),
            ]
        )
    return rows


TRAFFIC_HEADER = [
    "set",
    LABEL,
    "successful robots %",
    "matings / robot",
    "matings / robot / 1000 cycles",
    "genome kB / robot",
    "genome kB / successful robot",
]

CELL_TRAFFIC_HEADER = ["set", "p", *TRAFFIC_HEADER[2:]]

TRAFFIC_NOTE = (
    "Reproduction and genome traffic over the whole run, pooled over the robots of the finished "
    "runs: a robot mates when it receives the child of its parent group (every "
    "reproduction_interval cycles under mating = clock, on meeting another robot under "
    "encounter, never at p = 1), and receives the parents' genomes in the compact wire encoding "
    "(under trivial reproduction the chosen parent's unless it is its own, under Cross every "
    "other parent's; 1 kB = 1,000 bytes). The last column is over the successful robots alone "
    "(final fitness > 0). n/a: runs stored before schema revision 0005, which did not record it."
)


TRAFFIC_NOT_RECORDED = (
    "Reproduction and genome traffic: not recorded (every run of this study was stored before "
    "schema revision 0005)."
)


def _traffic_recorded(report: Report) -> bool:
    """Whether some run of the report recorded its genome traffic."""
    return any(row.summary.traffic.matings is not None for row in report.tables.cells)


def _traffic_value(value: float | None, digits: int) -> str:
    """A traffic figure: "n/a" where not recorded, "-" where there is no robot."""
    if value is None:
        return "n/a"
    return "-" if math.isnan(value) else f"{value:,.{digits}f}"


def _traffic_cells(s: Summary) -> list[str]:
    """Success beside the traffic: successful robots %, matings per robot and per 1,000 cycles,
    kB received per robot and per successful robot."""
    t = s.traffic
    per_successful = t.kb_per_successful_robot
    return [
        s.robot_rate.percent(),
        _traffic_value(t.matings_per_robot, 1),
        _traffic_value(t.matings_per_1000, 2),
        _traffic_value(t.kb_per_robot, 2),
        (
            "no successful robot"
            if per_successful is not None and t.robots and not t.successful_robots
            else _traffic_value(per_successful, 2)
        ),
    ]


def _traffic_set_cells(report: Report) -> list[list[str]]:
    return [[n, label, *_traffic_cells(s)] for n, label, s, _ in _set_rows(report)]


def _traffic_cell_cells(report: Report) -> list[list[str]]:
    return [
        [row.cell.set_key.label, str(row.cell.parents), *_traffic_cells(row.summary)]
        for row in report.tables.cells
    ]


def _set_sections(report: Report) -> list[tuple[str, list[str], list[list[str]], str]]:
    """The per-set tables beyond success: (title, header, rows, note) each."""
    return [
        (
            "Successful and failed runs per set (p >= 2)",
            INSIDE_HEADER,
            _inside_set_cells(report),
            INSIDE_NOTE,
        ),
        (
            "Discovery per set (p >= 2)",
            DISCOVERY_HEADER,
            _discovery_set_cells(report),
            DISCOVERY_NOTE,
        ),
        ("Exploit guard per set (p >= 2)", GUARD_HEADER, _guard_set_cells(report), GUARD_NOTE),
    ] + (
        [
            (
                "Reproduction and genome traffic per set (p >= 2)",
                TRAFFIC_HEADER,
                _traffic_set_cells(report),
                TRAFFIC_NOTE,
            )
        ]
        if _traffic_recorded(report)
        else []
    )


def _share(value: float) -> str:
    return "" if math.isnan(value) else f"{100 * value:.1f}"


def _rate(value: float) -> str:
    return "" if math.isnan(value) else f"{value:.1f}"


def markdown_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """A Markdown table's lines, with any "|" inside a cell escaped."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cell.replace("|", "\\|") for cell in row) + " |" for row in rows]
    return lines


INTERVALS_NOTE = (
    "Intervals are 95 %: Wilson score intervals for successful runs; for successful robots a "
    "percentile bootstrap over runs (2000 resamples), because the robots of one run are not "
    "independent. Success: final fitness > 0 (robots), at least one successful robot (runs); "
    "mean fitness counts negative fitness as 0. Sets pool p = 2..10, as the paper's §5 does."
)


ACTIVITY_NOTE = (
    f"Moving %, blocked % and collisions are the robots' over the last "
    f"{DEFAULT_RULE.window:,} cycles of each run (blocked: cycles whose step was blocked, "
    "whatever the run's collision_count rule counts; empty for runs stored before it was "
    "recorded): a cell whose success comes with robots that hardly move (standing in a used-up "
    "Move state) or are blocked much of the time (pressing against walls) found an exploit of "
    "the fitness function, not collision avoidance."
)


def _no_findings_note(report: Report) -> str:
    """Why no finding has data, or "" if some has."""
    if not all(f.verdict is Verdict.NO_DATA for fs in report.findings.values() for f in fs):
        return ""
    if report.tables.progress[0] == 0:
        return "no run has finished yet."
    return (
        "each of the paper's findings compares sets, parent counts or p = 1, and these runs do "
        "not vary them."
    )


def to_markdown(report: Report) -> str:
    """The report as a Markdown document; figure paths are relative to its directory."""
    lines = [f"# Report: {report.name}", ""]
    if report.description:
        lines += [report.description, ""]
    lines += [_progress_line(report), ""]
    lines += ["## Success per set (p >= 2)", ""]
    lines += markdown_table(SET_HEADER, _set_cells(report))
    lines += ["", INTERVALS_NOTE, ""]
    note = comparability_note(report)
    if note:
        lines += [note, ""]
    if report.tables.paper_design:
        lines += [
            "The paper's figures (§5, §6) are beside ours; Δ is ours minus the paper's, "
            "in percentage points.",
            "",
        ]
    for title, header, rows, section_note in _set_sections(report):
        lines += [f"## {title}", ""]
        lines += markdown_table(header, rows)
        lines += ["", section_note, ""]
    if report.tables.effects:
        lines += ["## Per setting (p >= 2)", ""]
        lines += markdown_table(EFFECT_HEADER, _effect_cells(report))
        lines += ["", EFFECTS_NOTE, ""]
    lines += ["## Findings", ""]
    for variant, fs in report.findings.items():
        if all(f.verdict is Verdict.NO_DATA for f in fs):
            # A screening of one set and one p says nothing about the paper's findings.
            continue
        if variant:
            lines += [f"### Variant {variant}", ""]
        for f in fs:
            lines += [f"**{f.number}. {f.claim}** *{f.verdict.value}*: {f.summary}.", ""]
            lines += [f"- {c.describe()}" for c in f.comparisons]
            lines += [f"- {d}" for d in f.details]
            if f.comparisons or f.details:
                lines.append("")
    note = _no_findings_note(report)
    if note:
        lines += [f"*no data*: {note}", ""]
    lines += ["## Per cell", ""]
    lines += markdown_table(CELL_HEADER, _cell_cells(report))
    lines += [
        "",
        "Behaviour groups count the final robots of finished runs (docs/report.md gives the rule).",
        ACTIVITY_NOTE,
        "",
    ]
    lines += ["## Per cell: inside the runs", ""]
    lines += markdown_table(CELL_INSIDE_HEADER, _inside_cell_cells(report))
    lines += ["", INSIDE_NOTE, DISCOVERY_NOTE, ""]
    if _traffic_recorded(report):
        lines += ["## Per cell: reproduction and genome traffic", ""]
        lines += markdown_table(CELL_TRAFFIC_HEADER, _traffic_cell_cells(report))
        lines += ["", TRAFFIC_NOTE, ""]
    else:
        lines += [TRAFFIC_NOT_RECORDED, ""]
    if report.figures:
        lines += ["## Figures", ""]
        for caption, paths in report.figures.items():
            png = next((p for p in paths if p.suffix == ".png"), paths[0])
            lines += [f"![{caption}]({png.as_posix()})", "", f"*{caption}*", ""]
    lines += ["## Settings", "", "Shared by every run:", ""]
    lines += markdown_table(
        ["setting", "value"], [[k, str(v)] for k, v in sorted(report.settings.items())]
    )
    if report.grid:
        lines += ["", "Varied:", ""]
        lines += markdown_table(
            ["setting", "values"], [[k, ", ".join(map(str, v))] for k, v in report.grid.items()]
        )
    return "\n".join(lines) + "\n"


def print_report(report: Report, console: Console) -> None:
    """The terminal view: rich tables of sets, findings and cells."""
    console.print(f"[bold]{report.name}[/bold]  {report.description}")
    console.print(_progress_line(report))
    sets = Table(title="Success per set (p >= 2)", title_justify="left")
    for name in SET_HEADER:
        sets.add_column(name, justify="left" if name.startswith("Memory") else "right")
    for row in _set_cells(report):
        sets.add_row(*row)
    console.print(sets)
    console.print(INTERVALS_NOTE, style="dim")
    note = comparability_note(report)
    if note:
        console.print(note, style="yellow")
    for title, header, rows, section_note in _set_sections(report):
        console.print(_rich_table(title, header, rows))
        console.print(section_note, style="dim")
    if report.tables.effects:
        effects = Table(title="Per setting (p >= 2)", title_justify="left")
        for name in EFFECT_HEADER:
            effects.add_column(name, justify="left" if name in ("setting", "value") else "right")
        for row in _effect_cells(report):
            effects.add_row(*row)
        console.print(effects)
        console.print(EFFECTS_NOTE, style="dim")
    for variant, fs in report.findings.items():
        if all(f.verdict is Verdict.NO_DATA for f in fs):
            continue
        console.print(f"\n[bold]Findings{f' ({variant})' if variant else ''}[/bold]")
        for f in fs:
            console.print(f"{f.number}. {f.claim} [bold]{f.verdict.value}[/bold]: {f.summary}")
            for c in f.comparisons:
                console.print(f"   - {c.describe()}", style="dim")
    note = _no_findings_note(report)
    if note:
        console.print(f"\n[bold]Findings[/bold]: no data: {note}")
    cells = Table(title="Per cell", title_justify="left")
    for name in CELL_HEADER:
        cells.add_column(name, justify="left" if name == "set" else "right")
    for row in _cell_cells(report):
        cells.add_row(*row)
    console.print(cells)
    console.print(ACTIVITY_NOTE, style="dim")
    console.print(
        _rich_table("Per cell: inside the runs", CELL_INSIDE_HEADER, _inside_cell_cells(report))
    )
    console.print(f"{INSIDE_NOTE} {DISCOVERY_NOTE}", style="dim")
    if _traffic_recorded(report):
        console.print(
            _rich_table(
                "Per cell: reproduction and genome traffic",
                CELL_TRAFFIC_HEADER,
                _traffic_cell_cells(report),
            )
        )
        console.print(TRAFFIC_NOTE, style="dim")
    else:
        console.print(TRAFFIC_NOT_RECORDED, style="dim")
    for caption, paths in report.figures.items():
        console.print(f"{caption}: {', '.join(str(p) for p in paths)}")


def _rich_table(title: str, header: list[str], rows: list[list[str]]) -> Table:
    """A terminal table, the set's label (and the set column of per-cell tables) left-aligned."""
    table = Table(title=title, title_justify="left")
    for name in header:
        table.add_column(name, justify="left" if name in (LABEL, "set") else "right")
    for row in rows:
        table.add_row(*row)
    return table
