"""Success tables: per-cell and per-set success rates with 95 % intervals, beside the paper's.

The input is plain data, one :class:`ReportRun` per run of an experiment, so every function here
is pure and can be tested without a store. A *cell* is one combination of the paper's factors
(Memory Genome, task, recombination, parents) and of any other setting the experiment varies (its
*variant*); a *set* is a cell without the parent count, pooled over p >= 2 as in the paper's §5.

Intervals (docs/report.md):

- successful runs: Wilson score interval over the finished runs;
- successful robots: the robots of one run share a genome pool and are not independent, so the
  interval is a percentile bootstrap over runs (resample whole runs, take the pooled share of
  successful robots); with fewer than two runs it falls back to a Wilson interval over robots.

Inside the runs, every summary also gives the share of robots positive in the successful runs
(beside the paper's robots % over its runs %) and the :class:`Discovery` of its runs: when their
records first show a positive robot, and whether the failed runs never had one or lost it; and
its :class:`Traffic`: how often the robots mated and how many bytes of genome they received.
"""

from __future__ import annotations

import functools
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

#: Bootstrap resamples for the robot-level intervals; 2000 keeps the percentile ends stable to
#: about 0.5 percentage points at the paper's 26 to 234 runs per cell.
BOOTSTRAP_RESAMPLES = 2000

#: The paper's success rates per set, p = 1 left out (§5; docs/spec.md §9): set -> (robots, runs %).
PUBLISHED_SETS: dict[int, tuple[float, float]] = {
    1: (74.0, 93.1),
    2: (87.6, 99.5),
    3: (73.6, 87.2),
    4: (83.0, 99.5),
    5: (75.3, 92.7),
    6: (88.7, 99.6),
    7: (65.0, 83.3),
    8: (84.0, 100.0),
}

#: The paper's overall figures (§6): robots %, runs %.
PUBLISHED_OVERALL: tuple[float, float] = (78.3, 93.9)


def published_positive_share(published: tuple[float, float] | None) -> float | None:
    """The paper's share of robots positive in a successful run, in percent: its robots % over
    its runs % (a run of 26 robots counts as successful with one), None without figures."""
    return None if published is None else 100 * published[0] / published[1]


TASKS = ("collision_avoidance", "gate_passing")
RECOMBINATIONS = ("trivial", "cross")
TASK_LABELS = {"collision_avoidance": "Collision Avoidance", "gate_passing": "Gate Passing"}


@dataclass(frozen=True)
class ReportRun:
    """One run of an experiment as the report needs it.

    Attributes:
        memory_genome: the Memory Genome factor.
        task: "collision_avoidance" or "gate_passing".
        recombination: "trivial" or "cross".
        parents: the parent group size p.
        seed: the run's seed.
        status: "pending", "running", "finished", "failed" or "killed"; only finished runs count.
        robots: swarm size (0 where the run has not finished).
        successful_robots: robots with positive final fitness.
        mean_fitness: mean final fitness, negatives as 0.
        run_id: the run's id in the store, where it has one.
        varied: the other settings this experiment varies, as (key, value text) pairs sorted by
            key (empty for none); :attr:`variant` is their text.
        first_positive: the first recorded cycle at which a robot had fitness > 0 (its
            *discovery*); None if no record has one, or none is known.
        last_positive: the last such recorded cycle; None likewise.
        last_record: the run's last recorded cycle; None where its records are not known (an
            unfinished run).
        cycles: the run's length in cycles.
        matings: matings over the run, summed over its robots (reproductions in which a robot
            received a child); None where not recorded (a run stored before schema revision
            0005, or an unfinished one).
        genome_bytes: bytes of genome its robots received for them; None likewise.
        successful_genome_bytes: the bytes its successful robots received; None likewise.
    """

    memory_genome: bool
    task: str
    recombination: str
    parents: int
    seed: int
    status: str = "finished"
    robots: int = 0
    successful_robots: int = 0
    mean_fitness: float = 0.0
    run_id: int | None = None
    varied: tuple[tuple[str, str], ...] = ()
    first_positive: int | None = None
    last_positive: int | None = None
    last_record: int | None = None
    cycles: int = 0
    matings: int | None = None
    genome_bytes: int | None = None
    successful_genome_bytes: int | None = None

    @property
    def variant(self) -> str:
        """The varied settings as "key=value, ..." ("" for none), naming the cell's variant."""
        return ", ".join(f"{key}={value}" for key, value in self.varied)

    @property
    def finished(self) -> bool:
        """Whether the run has results."""
        return self.status == "finished"

    @property
    def successful(self) -> bool:
        """A run is successful if at least one robot is (§4)."""
        return self.successful_robots > 0

    @property
    def recorded(self) -> bool:
        """Whether the run has finished with records, so its discovery is known."""
        return self.finished and self.robots > 0 and self.last_record is not None

    @property
    def cell(self) -> CellKey:
        """The cell this run belongs to."""
        return CellKey(
            self.variant, self.memory_genome, self.task, self.recombination, self.parents
        )

    @property
    def set_key(self) -> SetKey:
        """The set (cell without the parent count) this run belongs to."""
        return SetKey(self.variant, self.memory_genome, self.task, self.recombination)


@dataclass(frozen=True, order=True)
class SetKey:
    """A set of the paper's Table 2 (Memory Genome x task x recombination), within a variant."""

    variant: str
    memory_genome: bool
    task: str
    recombination: str

    @property
    def paper_set(self) -> int | None:
        """The set's number in the paper's Table 2 (1..8), None for factors outside it."""
        if self.task not in TASKS or self.recombination not in RECOMBINATIONS:
            return None
        return (
            1
            + int(self.memory_genome)
            + 2 * TASKS.index(self.task)
            + 4 * RECOMBINATIONS.index(self.recombination)
        )

    @property
    def published(self) -> tuple[float, float] | None:
        """The paper's (robots %, runs %) for the set, None for a set outside its Table 2."""
        number = self.paper_set
        return PUBLISHED_SETS[number] if number is not None else None

    @property
    def label(self) -> str:
        """A short label, e.g. "MG, Gate Passing, cross"."""
        parts = [
            "MG" if self.memory_genome else "no MG",
            TASK_LABELS.get(self.task, self.task),
            self.recombination,
        ]
        if self.variant:
            parts.append(self.variant)
        return ", ".join(parts)


@dataclass(frozen=True, order=True)
class CellKey:
    """One cell of an experiment: a set and a parent count."""

    variant: str
    memory_genome: bool
    task: str
    recombination: str
    parents: int

    @property
    def set_key(self) -> SetKey:
        """The set this cell belongs to."""
        return SetKey(self.variant, self.memory_genome, self.task, self.recombination)


@dataclass(frozen=True)
class Proportion:
    """A proportion with its 95 % interval; all three are NaN when there are no trials.

    Attributes:
        successes: the count of successes.
        trials: the count of trials.
        estimate: successes / trials, in 0..1.
        low: lower end of the interval, in 0..1.
        high: upper end of the interval, in 0..1.
        method: "wilson" or "bootstrap".
    """

    successes: int
    trials: int
    estimate: float
    low: float
    high: float
    method: str

    def percent(self) -> str:
        """The estimate and interval as "74.0 [70.1, 77.6]" (percent), "-" without trials."""
        if self.trials == 0:
            return "-"
        return f"{100 * self.estimate:.1f} [{100 * self.low:.1f}, {100 * self.high:.1f}]"


@dataclass(frozen=True)
class Summary:
    """Success figures for a group of runs (a cell, a set or everything).

    Attributes:
        runs_total: runs of the group in the experiment, finished or not.
        runs: finished runs.
        successful_runs: finished runs with at least one successful robot.
        robots: robots over the finished runs.
        successful_robots: successful robots over the finished runs.
        mean_fitness: mean over finished runs of the population's mean fitness (negatives as 0).
        run_rate: share of successful runs (Wilson).
        robot_rate: share of successful robots (bootstrap over runs).
        positive_in_successful: share of successful robots among the robots of the successful
            runs (bootstrap over those runs); NaN without a successful run.
        discovery: when the runs first had a positive robot, and how the failed ones failed.
        traffic: how often the robots of the finished runs mated and what they received.
    """

    runs_total: int
    runs: int
    successful_runs: int
    robots: int
    successful_robots: int
    mean_fitness: float
    run_rate: Proportion
    robot_rate: Proportion
    positive_in_successful: Proportion
    discovery: Discovery
    traffic: Traffic


#: The shares of runs at which :class:`Discovery` gives the discovery time.
DISCOVERY_QUANTILES = (0.25, 0.5, 0.75)


@dataclass(frozen=True)
class Discovery:
    """When a group of finished runs first had a robot with fitness > 0 in its records, and, for
    the runs that failed, whether they never had one or had one and lost it.

    Attributes:
        runs: finished runs whose records are known.
        quartiles: per share of :data:`DISCOVERY_QUANTILES`, the first recorded cycle by which
            that share of the runs had had a positive robot (the smallest cycle c with at least
            that share of runs discovered at c or before); None where the share is reached only
            by counting runs that never had one.
        never: the share of runs whose records never show a positive robot (Wilson).
        failed: runs that ended without a successful robot.
        failed_never: failed runs that never had a positive robot in any record.
        failed_lost: failed runs that had one in some record and lost it by the end.
    """

    runs: int
    quartiles: tuple[int | None, ...]
    never: Proportion
    failed: int
    failed_never: int
    failed_lost: int


@dataclass(frozen=True)
class Traffic:
    """The genome traffic of a group of finished runs, pooled over their robots.

    Attributes:
        robots: robots over the runs.
        robot_cycles: robots x cycles over the runs.
        successful_robots: robots with final fitness > 0 over the runs.
        matings: matings over the runs (a robot receiving a child); None if some run did not
            record them (stored before schema revision 0005).
        genome_bytes: bytes of genome received for them (marbctl.model.wire); None likewise.
        successful_genome_bytes: the bytes the successful robots received; None likewise.
    """

    robots: int
    robot_cycles: int
    successful_robots: int
    matings: int | None
    genome_bytes: int | None
    successful_genome_bytes: int | None

    @property
    def matings_per_robot(self) -> float | None:
        """Matings per robot over a run; None if not recorded, NaN without robots."""
        return None if self.matings is None else _ratio(self.matings, self.robots)

    @property
    def matings_per_1000(self) -> float | None:
        """The reproduction rate: matings per robot and 1,000 cycles; None if not recorded."""
        return None if self.matings is None else _ratio(1000 * self.matings, self.robot_cycles)

    @property
    def kb_per_robot(self) -> float | None:
        """Kilobytes (1,000 bytes) of genome received per robot over a run; None if not
        recorded."""
        return None if self.genome_bytes is None else _ratio(self.genome_bytes, 1000 * self.robots)

    @property
    def kb_per_successful_robot(self) -> float | None:
        """Kilobytes of genome received per successful robot, over them alone; None if not
        recorded, NaN without a successful robot."""
        if self.successful_genome_bytes is None:
            return None
        return _ratio(self.successful_genome_bytes, 1000 * self.successful_robots)


def _ratio(numerator: int, denominator: int) -> float:
    return numerator / denominator if denominator else math.nan


def _sum_recorded(values: Iterable[int | None]) -> int | None:
    """The sum, or None if any value is None (not recorded)."""
    total = 0
    for value in values:
        if value is None:
            return None
        total += value
    return total


def traffic_of(runs: Iterable[ReportRun]) -> Traffic:
    """The genome traffic of the finished runs among ``runs``, pooled over their robots."""
    done = [r for r in runs if r.finished and r.robots > 0]
    return Traffic(
        robots=sum(r.robots for r in done),
        robot_cycles=sum(r.robots * r.cycles for r in done),
        successful_robots=sum(r.successful_robots for r in done),
        matings=_sum_recorded(r.matings for r in done),
        genome_bytes=_sum_recorded(r.genome_bytes for r in done),
        successful_genome_bytes=_sum_recorded(r.successful_genome_bytes for r in done),
    )


@dataclass(frozen=True)
class CellRow:
    """One row of the per-cell table."""

    cell: CellKey
    summary: Summary


@dataclass(frozen=True)
class SetRow:
    """One row of the paper's §5 table: a set pooled over p >= 2, beside the published figures.

    Attributes:
        key: the set.
        summary: the pooled figures over p >= 2.
        published: (robots %, runs %) from the paper where the set is one of Table 2's.
    """

    key: SetKey
    summary: Summary
    published: tuple[float, float] | None = None

    @property
    def differences(self) -> tuple[float, float] | None:
        """(robots, runs) here minus published, in percentage points; None where not comparable."""
        if self.published is None or self.summary.runs == 0:
            return None
        return (
            100 * self.summary.robot_rate.estimate - self.published[0],
            100 * self.summary.run_rate.estimate - self.published[1],
        )


@dataclass(frozen=True)
class EffectRow:
    """One value of one setting the experiment varies beyond the paper's factors, pooled over
    every other factor and p >= 2: the setting's main effect in a factorial screening.

    Attributes:
        key: the setting.
        value: its value, as text.
        summary: the pooled figures of the runs with that value.
        variants: the variants (``ReportRun.variant``) of those runs, to pool per-cell data.
    """

    key: str
    value: str
    summary: Summary
    variants: frozenset[str]


@dataclass(frozen=True)
class SuccessTables:
    """Everything the success part of a report shows.

    Attributes:
        cells: one row per cell, sorted by set then parents.
        sets: one row per set, pooled over p >= 2 (the paper's §5 table).
        overall: all sets pooled over p >= 2.
        paper_design: whether the experiment covers all eight sets at p = 1..10, so the overall
            figures compare with the paper's §6.
        progress: (finished runs, all runs).
        effects: per varied setting beyond the paper's factors (with two values or more) and
            value, the pooled figures (:func:`setting_effects`).
    """

    cells: list[CellRow]
    sets: list[SetRow]
    overall: Summary
    paper_design: bool
    progress: tuple[int, int] = field(default=(0, 0))
    effects: list[EffectRow] = field(default_factory=list)

    @property
    def overall_differences(self) -> tuple[float, float] | None:
        """Overall (robots, runs) minus the paper's §6 figures in points (paper design only)."""
        if not self.paper_design or self.overall.runs == 0:
            return None
        return (
            100 * self.overall.robot_rate.estimate - PUBLISHED_OVERALL[0],
            100 * self.overall.run_rate.estimate - PUBLISHED_OVERALL[1],
        )


def wilson(successes: int, trials: int, confidence: float = 0.95) -> Proportion:
    """The Wilson score interval for a binomial proportion (scipy's ``binomtest``).

    Args:
        successes: count of successes, 0..trials.
        trials: count of trials, >= 0.
        confidence: coverage of the interval, in (0, 1).

    Raises:
        ValueError: successes outside 0..trials.
    """
    if trials < 0 or not 0 <= successes <= trials:
        raise ValueError(f"expected 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return Proportion(0, 0, math.nan, math.nan, math.nan, "wilson")
    low, high = _wilson_bounds(successes, trials, confidence)
    return Proportion(successes, trials, successes / trials, low, high, "wilson")


@functools.cache
def _wilson_bounds(successes: int, trials: int, confidence: float) -> tuple[float, float]:
    # binomtest computes its exact p-value too, a millisecond a call; a report asks for the same
    # few counts again and again (every cell of a screening has the same number of runs).
    interval = stats.binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return float(interval.low), float(interval.high)


def cluster_bootstrap(
    successes: Sequence[int] | np.ndarray,
    sizes: Sequence[int] | np.ndarray,
    confidence: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = 0,
) -> Proportion:
    """A pooled proportion over clusters with a percentile bootstrap interval over clusters
    (scipy's ``bootstrap``, resampling the clusters' successes and sizes in pairs).

    Used for successful robots: each run is a cluster of robots whose outcomes are correlated
    (runs are nearly all or nothing), so resampling robots would make the interval far too narrow.

    Args:
        successes: successes per cluster (successful robots per run), shape (clusters,).
        sizes: trials per cluster (robots per run), shape (clusters,), each >= 1.
        confidence: coverage of the interval.
        resamples: bootstrap resamples.
        seed: seed of the resampling, fixed so a report is reproducible.
    """
    k = np.asarray(successes, dtype=np.int64)
    n = np.asarray(sizes, dtype=np.int64)
    if k.shape != n.shape or np.any(n < 1) or np.any(k < 0) or np.any(k > n):
        raise ValueError("expected matching successes and sizes with 0 <= successes <= sizes >= 1")
    total_k, total_n = int(k.sum()), int(n.sum())
    if len(k) < 2:
        return wilson(total_k, total_n, confidence)
    result = stats.bootstrap(
        (k, n),
        _pooled_share,
        paired=True,
        vectorized=True,
        n_resamples=resamples,
        confidence_level=confidence,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    interval = result.confidence_interval
    return Proportion(
        total_k, total_n, total_k / total_n, float(interval.low), float(interval.high), "bootstrap"
    )


def _pooled_share(successes: np.ndarray, sizes: np.ndarray, axis: int = -1) -> np.ndarray:
    """The pooled proportion of resampled clusters (scipy's vectorised statistic)."""
    return successes.sum(axis=axis) / sizes.sum(axis=axis)


def summarize(runs: Iterable[ReportRun]) -> Summary:
    """Success figures for a group of runs; unfinished runs count only in ``runs_total``."""
    all_runs = list(runs)
    done = [r for r in all_runs if r.finished and r.robots > 0]
    successes = [r.successful_robots for r in done]
    sizes = [r.robots for r in done]
    successful_runs = sum(r.successful for r in done)
    won = [r for r in done if r.successful]
    return Summary(
        runs_total=len(all_runs),
        runs=len(done),
        successful_runs=successful_runs,
        robots=sum(sizes),
        successful_robots=sum(successes),
        mean_fitness=float(np.mean([r.mean_fitness for r in done])) if done else math.nan,
        run_rate=wilson(successful_runs, len(done)),
        robot_rate=(cluster_bootstrap(successes, sizes) if done else wilson(0, 0)),
        positive_in_successful=(
            cluster_bootstrap([r.successful_robots for r in won], [r.robots for r in won])
            if won
            else wilson(0, 0)
        ),
        discovery=discovery_of(done),
        traffic=traffic_of(done),
    )


def discovery_of(runs: Iterable[ReportRun]) -> Discovery:
    """The discovery times and failure kinds of the finished runs with known records."""
    recorded = [r for r in runs if r.recorded]
    times = np.array([math.inf if r.first_positive is None else r.first_positive for r in recorded])
    quartiles: tuple[int | None, ...] = (None,) * len(DISCOVERY_QUANTILES)
    if len(times):
        # inverted_cdf picks a recorded cycle (or inf, a run that never discovered) rather than
        # interpolating between two.
        picked = np.quantile(times, DISCOVERY_QUANTILES, method="inverted_cdf")
        quartiles = tuple(None if math.isinf(t) else int(t) for t in picked)
    failed = [r for r in recorded if not r.successful]
    never = sum(r.first_positive is None for r in recorded)
    failed_never = sum(r.first_positive is None for r in failed)
    return Discovery(
        runs=len(recorded),
        quartiles=quartiles,
        never=wilson(never, len(recorded)),
        failed=len(failed),
        failed_never=failed_never,
        failed_lost=len(failed) - failed_never,
    )


def setting_effects(runs: Iterable[ReportRun]) -> list[EffectRow]:
    """Each varied setting's values, each pooled over every other factor and p >= 2.

    Settings come in the order of the runs' ``varied`` pairs, values in the order they first
    appear among the runs (an experiment's runs follow its grid); a setting with one value only
    is left out.
    """
    groups: dict[str, dict[str, list[ReportRun]]] = {}
    for run in runs:
        if run.parents < 2:
            continue
        for key, value in run.varied:
            groups.setdefault(key, {}).setdefault(value, []).append(run)
    return [
        EffectRow(key, value, summarize(rs), frozenset(r.variant for r in rs))
        for key, values in groups.items()
        if len(values) >= 2
        for value, rs in values.items()
    ]


def success_tables(runs: Iterable[ReportRun]) -> SuccessTables:
    """The per-cell table, the per-set table (p >= 2) and the overall figures.

    Args:
        runs: every run of one experiment, finished or not.
    """
    all_runs = list(runs)
    by_cell: dict[CellKey, list[ReportRun]] = defaultdict(list)
    by_set: dict[SetKey, list[ReportRun]] = defaultdict(list)
    for run in all_runs:
        by_cell[run.cell].append(run)
        if run.parents >= 2:
            by_set[run.set_key].append(run)
    cells = [CellRow(cell, summarize(by_cell[cell])) for cell in sorted(by_cell)]
    sets = []
    for key in sorted(by_set, key=_set_order):
        sets.append(SetRow(key, summarize(by_set[key]), key.published))
    overall = summarize(r for r in all_runs if r.parents >= 2)
    finished = sum(r.finished for r in all_runs)
    return SuccessTables(
        cells=sorted(cells, key=lambda row: (_set_order(row.cell.set_key), row.cell.parents)),
        sets=sets,
        overall=overall,
        paper_design=is_paper_design(all_runs),
        progress=(finished, len(all_runs)),
        effects=setting_effects(all_runs),
    )


def is_paper_design(runs: Iterable[ReportRun]) -> bool:
    """Whether the runs cover the paper's eight sets at every p = 1..10, with no other variant."""
    present = {(r.variant, r.memory_genome, r.task, r.recombination, r.parents) for r in runs}
    wanted = {
        ("", mg, task, recombination, p)
        for mg in (False, True)
        for task in TASKS
        for recombination in RECOMBINATIONS
        for p in range(1, 11)
    }
    return present == wanted


def _set_order(key: SetKey) -> tuple[str, int, str, str, bool]:
    # Table 2's numbering first, so the table reads as the paper's list (1) .. (8).
    number = key.paper_set
    return (
        key.variant,
        number if number is not None else 99,
        key.task,
        key.recombination,
        key.memory_genome,
    )
