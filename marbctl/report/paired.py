"""Two readings compared run by run: ``marbctl compare``.

Experiment files that share a base seed and the paper's grid give the runs of a cell the same
seeds (docs/spec.md §9), so a run under one reading has a partner under the other: the same
cell, replicate and seed, the same start and the same random stream up to where the readings
part. Comparing partners removes the seeds' variation, which dwarfs most readings' effects.

A side is an experiment, or the runs of one experiment with given values of the paper's factors
or of other settings it varies (``memory_value:memory_value=earned,parents=5``). Runs pair when
they have the same paper factors (Memory Genome, task, recombination, parents), the same seed
and the same values of every other varied setting except those the sides select on. For each
group of pairs (each set over p >= 2, each p over all sets, and every pair with p >= 2),
successful robots are compared by the mean of the per-pair differences of the robots' shares,
with a percentile bootstrap interval over pairs and the Wilcoxon signed-rank test; successful
runs by McNemar's exact test on the pairs where exactly one run succeeds. The exploit guard of
each side (the successful robots' moving and blocked shares over the last cycles of their runs)
is read beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from marbctl.errors import MarbctlError
from marbctl.report.document import markdown_table
from marbctl.report.findings import format_p
from marbctl.report.groups import DEFAULT_RULE
from marbctl.report.source import (
    FACTORS,
    ReportSourceError,
    cell_matches,
    load_experiment_data,
    parse_cell_filter,
)
from marbctl.report.tables import BOOTSTRAP_RESAMPLES, ReportRun, SetKey
from marbctl.store.queries import Activity, window_activity
from marbctl.store.storage import Storage

#: Seed of the bootstrap resampling, fixed so that a comparison is reproducible.
BOOTSTRAP_SEED = 2009


class PairingError(MarbctlError, ValueError):
    """Sides that cannot be paired: a malformed side, or two runs of one side with one key."""


@dataclass(frozen=True)
class Side:
    """One reading's runs.

    Attributes:
        label: how the comparison names it (the side as given).
        runs: its runs (finished or not; only finished runs pair).
        selected: the settings beyond the paper's factors it was selected on, as (key, value
            text) pairs; they are left out of the pairing key.
        guard: per run id, the successful robots' activity over the last cycles of the run.
    """

    label: str
    runs: Sequence[ReportRun]
    selected: tuple[tuple[str, str], ...] = ()
    guard: Mapping[int, Activity] | None = None


def parse_side(text: str) -> tuple[str, dict[str, str]]:
    """``"name"`` or ``"name:key=value,key=value"`` as the experiment's name and the selection.

    Raises:
        PairingError: an empty name, or a selection item that is not key=value.
    """
    name, _, selection = text.partition(":")
    if not name:
        raise PairingError(f"side {text!r}: expected an experiment name before ':'")
    try:
        return name, parse_cell_filter(selection)
    except ReportSourceError as error:
        raise PairingError(f"side {text!r}: {error}") from None


def select(runs: Iterable[ReportRun], wanted: Mapping[str, str]) -> list[ReportRun]:
    """The runs with the wanted values: of the paper's factors (as a cell selection takes
    them) and of the other varied settings (compared as the report writes them)."""
    factors = {k: v for k, v in wanted.items() if k in FACTORS}
    others = {k: v for k, v in wanted.items() if k not in FACTORS}
    return [
        r
        for r in runs
        if cell_matches(r.cell, factors)
        and all(dict(r.varied).get(k) == v for k, v in others.items())
    ]


def load_side(storage: Storage, text: str) -> Side:
    """A side (``name`` or ``name:key=value,...``) read from the store, with its guard.

    Raises:
        PairingError: a malformed side, a key the experiment does not vary beyond the paper's
            factors, or a selection that matches no run.
        ExperimentNotFoundError: no experiment of that name.
    """
    name, wanted = parse_side(text)
    data = load_experiment_data(storage, storage.get_experiment(name))
    varied = {k for run in data.runs for k, _ in run.varied}
    unknown = sorted(set(wanted) - varied - set(FACTORS))
    if unknown:
        offered = ", ".join([*FACTORS, *sorted(varied)])
        raise PairingError(
            f"side {text!r}: experiment {name!r} in {storage.path} does not vary "
            f"{', '.join(unknown)} (expected one of {offered})"
        )
    runs = select(data.runs, wanted)
    if not runs:
        raise PairingError(f"side {text!r}: no run of {name!r} in {storage.path} matches")
    guard = window_activity(
        storage, data.experiment.experiment_id, DEFAULT_RULE.window, successful_only=True
    )
    selected = tuple(sorted((k, v) for k, v in wanted.items() if k not in FACTORS))
    return Side(text, runs, selected, guard)


@dataclass(frozen=True)
class PairedRow:
    """One group of pairs compared.

    Attributes:
        label: the group ("all, p >= 2", a set's label, "p = 5").
        pairs: the pairs of finished runs.
        identical: pairs whose two runs ended with the same successful robots and mean fitness
            (where the readings coincide, as they do when nothing sets them apart).
        robots_base: the base side's share of successful robots, pooled (0..1); _other likewise.
        difference: mean over pairs of other's share minus base's, in points.
        low: the difference's 95 % percentile bootstrap interval over pairs, in points; high
            likewise.
        wilcoxon_p: two-sided p of the Wilcoxon signed-rank test on the pairs' differences (1
            where every difference is 0).
        runs_base: the base side's share of successful runs (0..1); _other likewise.
        only_base: pairs where only the base run succeeded; only_other likewise.
        mcnemar_p: two-sided p of McNemar's exact test on those pairs.
    """

    label: str
    pairs: int
    identical: int
    robots_base: float
    robots_other: float
    difference: float
    low: float
    high: float
    wilcoxon_p: float
    runs_base: float
    runs_other: float
    only_base: int
    only_other: int
    mcnemar_p: float


@dataclass(frozen=True)
class Guard:
    """The exploit guard of one side over its paired runs with p >= 2.

    Attributes:
        label: the side.
        successful: the successful robots' activity, summed (None where not stored).
    """

    label: str
    successful: Activity | None


@dataclass(frozen=True)
class PairedComparison:
    """Everything ``marbctl compare`` shows.

    Attributes:
        base: the base side's label; other likewise.
        rows: all pairs with p >= 2, then each set, then each p (p = 1 included).
        unpaired_base: finished runs of the base side without a finished partner; _other
            likewise.
        guards: the two sides' exploit guards.
    """

    base: str
    other: str
    rows: list[PairedRow]
    unpaired_base: int
    unpaired_other: int
    guards: tuple[Guard, Guard]


Pair = tuple[ReportRun, ReportRun]


def _key(run: ReportRun, ignored: set[str]) -> tuple[Any, ...]:
    rest = tuple((k, v) for k, v in run.varied if k not in ignored)
    return (run.memory_genome, run.task, run.recombination, run.parents, run.seed, rest)


def pair_runs(base: Side, other: Side) -> tuple[list[Pair], int, int]:
    """The finished runs of the two sides matched into pairs, and how many of each had none.

    Raises:
        PairingError: two finished runs of one side share a key (the sides need narrower
            selections: a setting varied beyond the selected ones with the same seeds).
    """
    ignored = {k for k, _ in base.selected} | {k for k, _ in other.selected}
    keyed: list[dict[tuple[Any, ...], ReportRun]] = []
    for side in (base, other):
        runs: dict[tuple[Any, ...], ReportRun] = {}
        for run in side.runs:
            if not (run.finished and run.robots > 0):
                continue
            key = _key(run, ignored)
            if key in runs:
                raise PairingError(
                    f"{side.label}: two runs of {run.set_key.label}, p = {run.parents} have seed "
                    f"{run.seed}; "
                    "select one value of every setting varied with the same seeds "
                    "(name:key=value,...)"
                )
            runs[key] = run
        keyed.append(runs)
    base_runs, other_runs = keyed
    pairs = [(run, other_runs[key]) for key, run in base_runs.items() if key in other_runs]
    return pairs, len(base_runs) - len(pairs), len(other_runs) - len(pairs)


def _share(run: ReportRun) -> float:
    return run.successful_robots / run.robots


def paired_row(
    label: str, pairs: Sequence[Pair], resamples: int = BOOTSTRAP_RESAMPLES
) -> PairedRow:
    """Compare one group of pairs (see the module's description)."""
    n = len(pairs)
    if n == 0:
        nan = math.nan
        return PairedRow(label, 0, 0, nan, nan, nan, nan, nan, nan, nan, nan, 0, 0, nan)
    base = np.array([_share(a) for a, _ in pairs])
    other = np.array([_share(b) for _, b in pairs])
    diffs = 100.0 * (other - base)
    if n > 1:
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        means = diffs[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
        low, high = (float(v) for v in np.percentile(means, [2.5, 97.5]))
    else:
        low = high = float(diffs[0])
    wilcoxon_p = 1.0 if not np.any(diffs) else float(stats.wilcoxon(diffs).pvalue)
    only_base = sum(a.successful and not b.successful for a, b in pairs)
    only_other = sum(b.successful and not a.successful for a, b in pairs)
    discordant = only_base + only_other
    mcnemar_p = float(stats.binomtest(only_base, discordant, 0.5).pvalue) if discordant else 1.0
    identical = sum(
        a.successful_robots == b.successful_robots and a.mean_fitness == b.mean_fitness
        for a, b in pairs
    )
    return PairedRow(
        label=label,
        pairs=n,
        identical=identical,
        robots_base=sum(a.successful_robots for a, _ in pairs) / sum(a.robots for a, _ in pairs),
        robots_other=sum(b.successful_robots for _, b in pairs) / sum(b.robots for _, b in pairs),
        difference=float(diffs.mean()),
        low=low,
        high=high,
        wilcoxon_p=wilcoxon_p,
        runs_base=sum(a.successful for a, _ in pairs) / n,
        runs_other=sum(b.successful for _, b in pairs) / n,
        only_base=only_base,
        only_other=only_other,
        mcnemar_p=mcnemar_p,
    )


def _set_label(key: SetKey) -> str:
    """A set's label with its number in the paper: "set 2: MG, Collision Avoidance, trivial"."""
    return f"set {key.paper_set}: {key.label}" if key.paper_set is not None else key.label


def _guard(side: Side, runs: Iterable[ReportRun]) -> Guard:
    if side.guard is None:
        return Guard(side.label, None)
    total = Activity()
    for run in runs:
        if run.run_id is not None and run.run_id in side.guard:
            total = total + side.guard[run.run_id]
    return Guard(side.label, total)


def compare_sides(base: Side, other: Side) -> PairedComparison:
    """Pair two sides' runs and compare them overall (p >= 2), per set and per p."""
    pairs, unpaired_base, unpaired_other = pair_runs(base, other)
    reproducing = [(a, b) for a, b in pairs if a.parents >= 2]

    def groups(key: Callable[[ReportRun], Any], chosen: Sequence[Pair]) -> dict[Any, list[Pair]]:
        grouped: dict[Any, list[Pair]] = {}
        for pair in chosen:
            grouped.setdefault(key(pair[0]), []).append(pair)
        return dict(sorted(grouped.items(), key=lambda item: item[0]))

    rows = [paired_row("all, p >= 2", reproducing)]
    by_set = groups(lambda r: SetKey("", r.memory_genome, r.task, r.recombination), reproducing)
    ordered = sorted(by_set.items(), key=lambda item: (item[0].paper_set or 99, item[0]))
    rows += [paired_row(_set_label(key), ps) for key, ps in ordered]
    rows += [paired_row(f"p = {p}", ps) for p, ps in groups(lambda r: r.parents, pairs).items()]
    guards = (
        _guard(base, (a for a, _ in reproducing)),
        _guard(other, (b for _, b in reproducing)),
    )
    return PairedComparison(base.label, other.label, rows, unpaired_base, unpaired_other, guards)


# Documents -------------------------------------------------------------------------------------

HEADER = [
    "pairs",
    "robots % base",
    "robots % other",
    "difference (points) [95 %]",
    "Wilcoxon p",
    "runs % base",
    "runs % other",
    "only base / only other",
    "McNemar p",
    "identical pairs",
]


def row_cells(row: PairedRow) -> list[str]:
    """A row's cells in :data:`HEADER`'s order, after its label."""
    if row.pairs == 0:
        return [row.label, "0", *["n/a"] * (len(HEADER) - 1)]
    return [
        row.label,
        str(row.pairs),
        f"{100 * row.robots_base:.1f}",
        f"{100 * row.robots_other:.1f}",
        f"{row.difference:+.1f} [{row.low:+.1f}, {row.high:+.1f}]",
        format_p(row.wilcoxon_p),
        f"{100 * row.runs_base:.1f}",
        f"{100 * row.runs_other:.1f}",
        f"{row.only_base} / {row.only_other}",
        format_p(row.mcnemar_p),
        str(row.identical),
    ]


def guard_cells(guard: Guard) -> list[str]:
    """The successful robots' moving and blocked shares of one side, in percent."""
    if guard.successful is None or not guard.successful.robot_cycles:
        return [guard.label, "n/a", "n/a"]
    s = guard.successful
    blocked = "n/a" if math.isnan(s.blocked_share) else f"{100 * s.blocked_share:.1f}"
    return [guard.label, f"{100 * s.moving_share:.1f}", blocked]


GUARD_HEADER = ["side", "successful robots moving %", "successful robots blocked %"]

EXPLANATION = (
    "Pairs: runs of the same cell and seed under the two readings (finished in both). Robots %: "
    "successful robots (final fitness > 0) pooled over the pairs' runs; the difference is the "
    "mean over pairs of other minus base, in points of the robots' share, with a percentile "
    "bootstrap interval over pairs; Wilcoxon: the signed-rank test on those differences. Runs: "
    "a run is successful with one successful robot; McNemar's exact test on the pairs where "
    "only one run succeeded. Identical pairs ended with the same successful robots and mean "
    "fitness under both readings."
)

GUARD_EXPLANATION = (
    "The exploit guard over the paired runs with p >= 2: the share of the successful robots' "
    "cycles, over the last cycles of their runs, in which they moved or were blocked. A reading "
    "that gains robots that stand still or press against walls gains an exploit, not a result."
)


def to_markdown(comparison: PairedComparison) -> str:
    """The comparison as a Markdown document."""
    lines = [
        f"# Paired comparison: {comparison.other} against {comparison.base}",
        "",
        f"Base: `{comparison.base}`; other: `{comparison.other}`. " + _unpaired_text(comparison),
        "",
    ]
    lines += markdown_table(["group", *HEADER], [row_cells(r) for r in comparison.rows])
    lines += ["", EXPLANATION, "", "## Exploit guard", ""]
    lines += markdown_table(GUARD_HEADER, [guard_cells(g) for g in comparison.guards])
    lines += ["", GUARD_EXPLANATION, ""]
    return "\n".join(lines)


def _unpaired_text(comparison: PairedComparison) -> str:
    return (
        f"Finished runs without a partner: {comparison.unpaired_base} of the base, "
        f"{comparison.unpaired_other} of the other."
    )


def to_json(comparison: PairedComparison) -> dict[str, Any]:
    """The comparison as plain data (NaN as None)."""

    def number(value: float) -> float | None:
        return None if math.isnan(value) else round(value, 6)

    def guard(g: Guard) -> dict[str, Any]:
        s = g.successful
        return {
            "side": g.label,
            "successful_moving_share": None if s is None else number(s.moving_share),
            "successful_blocked_share": None if s is None else number(s.blocked_share),
        }

    return {
        "base": comparison.base,
        "other": comparison.other,
        "unpaired_base": comparison.unpaired_base,
        "unpaired_other": comparison.unpaired_other,
        "rows": [
            {
                key: number(value) if isinstance(value, float) else value
                for key, value in vars(row).items()
            }
            for row in comparison.rows
        ],
        "guard": [guard(g) for g in comparison.guards],
    }
