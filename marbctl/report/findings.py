"""The paper's four findings (docs/spec.md §9), each put to a statistical test on a study's runs.

1. The Memory Genome is better in every set.
2. p = 1 stays near zero and far below p >= 2 (the paper: "p = 1 never succeeds", its charts
   "still slightly positive" because negative fitness counts as 0).
3. The best number of parents lies between 4 and 7.
4. Cross is better than trivial reproduction with the Memory Genome and worse without.

The unit of every test is the run (a seed), because the robots of one run are not independent.
Two tests per comparison of two groups of runs:

- Mann-Whitney U on the per-run share of successful robots (two-sided), with the rank-biserial
  correlation as effect size (+1: every run of the first group beats every run of the second);
- Fisher's exact test on successful runs (two-sided), with the odds ratio and the difference of
  the success rates.

A finding that makes several comparisons (one per set) judges them after a Holm correction at
alpha = 0.05, on the Mann-Whitney p-values (success of runs saturates near 100 % in the paper's
design, so the robot share is the more informative measure). The rules are in docs/report.md.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np
from scipy import stats

from marbctl.report.tables import (
    RECOMBINATIONS,
    TASK_LABELS,
    TASKS,
    Proportion,
    ReportRun,
    cluster_bootstrap,
    wilson,
)

ALPHA = 0.05

#: The parent counts the paper names as best (§5.3).
BEST_PARENTS = range(4, 8)


class Verdict(StrEnum):
    """How the data bear on a finding."""

    SUPPORTED = "supported"
    PARTLY = "partly supported"
    INCONCLUSIVE = "inconclusive"
    CONTRADICTED = "contradicted"
    NO_DATA = "no data"


@dataclass(frozen=True)
class Comparison:
    """Two groups of finished runs compared on successful robots and successful runs.

    Attributes:
        label: what is compared, e.g. "Collision Avoidance, trivial: MG vs no MG".
        expected: +1 if the finding expects group a to be better, -1 if worse.
        runs_a: finished runs in group a; runs_b likewise.
        robot_share_a: mean per-run share of successful robots in group a (0..1); _b likewise.
        run_rate_a: share of successful runs in group a (0..1); _b likewise.
        u_statistic: Mann-Whitney U of group a.
        u_p: its two-sided p-value.
        rank_biserial: effect size in -1..1, positive when group a's runs rank higher.
        fisher_p: two-sided p-value of Fisher's exact test on successful runs.
        odds_ratio: odds ratio of run success, a over b (may be 0 or inf).
        rate_difference: run_rate_a - run_rate_b.
        adjusted_p: u_p after the Holm correction over the finding's comparisons.
    """

    label: str
    expected: int
    runs_a: int
    runs_b: int
    robot_share_a: float
    robot_share_b: float
    run_rate_a: float
    run_rate_b: float
    u_statistic: float
    u_p: float
    rank_biserial: float
    fisher_p: float
    odds_ratio: float
    rate_difference: float
    adjusted_p: float = math.nan

    @property
    def direction(self) -> int:
        """+1 if group a's runs rank higher, -1 if lower, 0 for a tie or no data."""
        if math.isnan(self.rank_biserial) or self.rank_biserial == 0:
            return 0
        return 1 if self.rank_biserial > 0 else -1

    @property
    def verdict(self) -> Verdict:
        """Supported: significant in the expected direction; contradicted: significant against."""
        if self.runs_a == 0 or self.runs_b == 0:
            return Verdict.NO_DATA
        p = self.adjusted_p if not math.isnan(self.adjusted_p) else self.u_p
        if p < ALPHA and self.direction == self.expected:
            return Verdict.SUPPORTED
        if p < ALPHA and self.direction == -self.expected:
            return Verdict.CONTRADICTED
        return Verdict.INCONCLUSIVE

    def describe(self) -> str:
        """One line with both tests and their effect sizes."""
        if self.runs_a == 0 or self.runs_b == 0:
            return f"{self.label}: no finished runs in one group"
        holm = "" if math.isnan(self.adjusted_p) else f", Holm p = {format_p(self.adjusted_p)}"
        return (
            f"{self.label}: robots {100 * self.robot_share_a:.1f} % vs "
            f"{100 * self.robot_share_b:.1f} % (Mann-Whitney U = {self.u_statistic:g}, "
            f"p = {format_p(self.u_p)}{holm}, rank-biserial r = "
            f"{self.rank_biserial:+.2f}); runs {100 * self.run_rate_a:.1f} % vs "
            f"{100 * self.run_rate_b:.1f} % (Fisher p = {format_p(self.fisher_p)}, odds ratio "
            f"{_ratio(self.odds_ratio)}, difference {100 * self.rate_difference:+.1f} points); "
            f"n = {self.runs_a} vs {self.runs_b} runs"
        )


@dataclass(frozen=True)
class Finding:
    """One of the paper's findings with its verdict on this data.

    Attributes:
        number: 1..4, as listed in docs/spec.md §9.
        claim: the paper's claim.
        verdict: how the data bear on it.
        summary: one sentence saying why.
        comparisons: the group comparisons behind the verdict.
        details: further lines (per-set optima, counts).
    """

    number: int
    claim: str
    verdict: Verdict
    summary: str
    comparisons: tuple[Comparison, ...] = ()
    details: tuple[str, ...] = ()


def compare(
    a: Sequence[ReportRun], b: Sequence[ReportRun], label: str, expected: int
) -> Comparison:
    """Compare two groups of runs (unfinished runs are ignored).

    Args:
        a: the runs of the first group.
        b: the runs of the second group.
        label: what is compared.
        expected: +1 if the claim is that a is better than b, -1 if worse.
    """
    a = [r for r in a if r.finished and r.robots > 0]
    b = [r for r in b if r.finished and r.robots > 0]
    share_a = np.array([r.successful_robots / r.robots for r in a])
    share_b = np.array([r.successful_robots / r.robots for r in b])
    wins_a = sum(r.successful for r in a)
    wins_b = sum(r.successful for r in b)
    if not a or not b:
        nan = math.nan
        return Comparison(
            label, expected, len(a), len(b), nan, nan, nan, nan, nan, nan, nan, nan, nan, nan
        )
    if np.all(share_a == share_a[0]) and np.all(share_b == share_a[0]):
        # All runs equal (e.g. nothing succeeds anywhere): scipy returns NaN, the evidence is none.
        u, u_p = len(a) * len(b) / 2, 1.0
    else:
        result = stats.mannwhitneyu(share_a, share_b, alternative="two-sided")
        u, u_p = float(result.statistic), float(result.pvalue)
    fisher = stats.fisher_exact([[wins_a, len(a) - wins_a], [wins_b, len(b) - wins_b]])
    return Comparison(
        label=label,
        expected=expected,
        runs_a=len(a),
        runs_b=len(b),
        robot_share_a=float(share_a.mean()),
        robot_share_b=float(share_b.mean()),
        run_rate_a=wins_a / len(a),
        run_rate_b=wins_b / len(b),
        u_statistic=u,
        u_p=u_p,
        rank_biserial=2 * u / (len(a) * len(b)) - 1,
        fisher_p=float(fisher.pvalue),
        odds_ratio=float(fisher.statistic),
        rate_difference=wins_a / len(a) - wins_b / len(b),
    )


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values (NaN stays NaN), in the input's order."""
    indexed = [(p, i) for i, p in enumerate(p_values) if not math.isnan(p)]
    indexed.sort()
    adjusted = [math.nan] * len(p_values)
    running = 0.0
    for rank, (p, i) in enumerate(indexed):
        running = max(running, min(1.0, (len(indexed) - rank) * p))
        adjusted[i] = running
    return adjusted


def findings(runs: Iterable[ReportRun]) -> list[Finding]:
    """The four findings of docs/spec.md §9, judged on the runs of one experiment (one variant)."""
    all_runs = [r for r in runs if r.finished and r.robots > 0]
    return [
        memory_genome_finding(all_runs),
        single_parent_finding(all_runs),
        best_parents_finding(all_runs),
        cross_finding(all_runs),
    ]


def memory_genome_finding(runs: Sequence[ReportRun]) -> Finding:
    """Finding 1: with the Memory Genome better than without, in every (task, recombination)."""
    comparisons = []
    for task in TASKS:
        for recombination in RECOMBINATIONS:
            group = [
                r
                for r in runs
                if r.task == task and r.recombination == recombination and r.parents >= 2
            ]
            comparisons.append(
                compare(
                    [r for r in group if r.memory_genome],
                    [r for r in group if not r.memory_genome],
                    f"{TASK_LABELS[task]}, {recombination}: MG vs no MG",
                    expected=+1,
                )
            )
    return _judge(1, "The Memory Genome is better in every set.", comparisons)


def cross_finding(runs: Sequence[ReportRun]) -> Finding:
    """Finding 4: Cross beats trivial reproduction with the Memory Genome and loses without."""
    comparisons = []
    for memory_genome in (True, False):
        for task in TASKS:
            group = [
                r
                for r in runs
                if r.task == task and r.memory_genome == memory_genome and r.parents >= 2
            ]
            comparisons.append(
                compare(
                    [r for r in group if r.recombination == "cross"],
                    [r for r in group if r.recombination == "trivial"],
                    f"{'MG' if memory_genome else 'no MG'}, {TASK_LABELS[task]}: cross vs trivial",
                    expected=+1 if memory_genome else -1,
                )
            )
    return _judge(
        4,
        "Cross is better than trivial reproduction with the Memory Genome and worse without.",
        comparisons,
    )


#: Finding 2's "near zero": the 95 % upper bound on p = 1's share of successful robots is below
#: this (at most about one robot of a 26-robot swarm on average).
NEAR_ZERO = 0.05

#: Finding 2's "far below": p >= 2's share of successful robots has a 95 % lower bound at least
#: this many times p = 1's upper bound (and the difference is significant).
FAR_BELOW = 4.0


def single_parent_finding(runs: Sequence[ReportRun]) -> Finding:
    """Finding 2 as the paper states it: with p = 1 the share of successful robots stays near
    zero ("still slightly positive", §5.3) and far below the share with p >= 2.

    Near zero: the 95 % upper bound on p = 1's share (bootstrap over runs) is below
    :data:`NEAR_ZERO`; with no successful robot at all the bootstrap has no spread, and the bound
    is the Wilson upper bound on the share of runs with any, which the robot share cannot exceed.
    Far below: p = 1 is significantly below p >= 2 (Mann-Whitney on the per-run shares) and p >=
    2's lower bound is at least :data:`FAR_BELOW` times p = 1's upper bound. Supported when both
    hold, partly when one does; contradicted when neither does and p = 1's share is certainly
    not near zero (its lower bound at :data:`NEAR_ZERO` or above) or significantly above p >= 2's;
    inconclusive otherwise.
    """
    claim = "p = 1 stays near zero and far below p >= 2."
    single = [r for r in runs if r.parents == 1]
    others = [r for r in runs if r.parents >= 2]
    if not single:
        return Finding(2, claim, Verdict.NO_DATA, "no finished run with p = 1")
    comparison = compare(single, others, "p = 1 vs p >= 2", expected=-1)
    share = _robot_share(single)
    upper = _upper_bound(single, share)
    near = upper < NEAR_ZERO
    rest = _robot_share(others) if others else None
    far = (
        rest is not None
        and comparison.verdict is Verdict.SUPPORTED
        and rest.low >= FAR_BELOW * upper
    )
    wins = sum(r.successful for r in single)
    summary = (
        f"with p = 1, {share.successes} of {share.trials} robots succeed "
        f"({100 * share.estimate:.1f} %, 95 % upper bound {100 * upper:.1f} %, "
        f"{'below' if near else 'not below'} {100 * NEAR_ZERO:.0f} %), in {wins} of "
        f"{len(single)} runs"
    )
    if rest is not None:
        summary += (
            f"; with p >= 2, {100 * rest.estimate:.1f} % (lower bound {100 * rest.low:.1f} %, "
            f"{'at least' if rest.low >= FAR_BELOW * upper else 'less than'} {FAR_BELOW:g} times "
            f"p = 1's upper bound; Mann-Whitney p = {format_p(comparison.u_p)})"
        )
    if near and far:
        verdict = Verdict.SUPPORTED
    elif near or far:
        verdict = Verdict.PARTLY
    elif share.low >= NEAR_ZERO or comparison.verdict is Verdict.CONTRADICTED:
        verdict = Verdict.CONTRADICTED
    else:
        verdict = Verdict.INCONCLUSIVE
    details = []
    by_set: dict[tuple[bool, str, str], list[ReportRun]] = {}
    for r in runs:
        by_set.setdefault((r.memory_genome, r.task, r.recombination), []).append(r)
    for (memory_genome, task, recombination), group in sorted(by_set.items()):
        ones = [r for r in group if r.parents == 1]
        rest_of_set = [r for r in group if r.parents >= 2]
        if not ones:
            continue
        line = (
            f"{'MG' if memory_genome else 'no MG'}, {TASK_LABELS.get(task, task)}, "
            f"{recombination}: p = 1 robots {_robot_share(ones).percent()} %"
        )
        if rest_of_set:
            line += f", p >= 2 {_robot_share(rest_of_set).percent()} %"
        details.append(line)
    return Finding(2, claim, verdict, summary, (comparison,) if others else (), tuple(details))


def _robot_share(runs: Sequence[ReportRun]) -> Proportion:
    """The pooled share of successful robots of some runs, with its bootstrap over runs."""
    return cluster_bootstrap([r.successful_robots for r in runs], [r.robots for r in runs])


def _upper_bound(runs: Sequence[ReportRun], share: Proportion) -> float:
    if share.successes:
        return share.high
    return wilson(0, len(runs)).high


#: Finding 3 is supported only where the bootstrap puts the optimum in 4..7 this often.
CONFIDENT_OPTIMUM = 0.95


def best_parents_finding(
    runs: Sequence[ReportRun], resamples: int = 2000, seed: int = 0
) -> Finding:
    """Finding 3: the share of successful robots peaks at a p between 4 and 7.

    The optimum is the p with the highest mean per-run share of successful robots over all sets;
    its uncertainty is a bootstrap over runs within each p (how often the resampled optimum falls
    in 4..7). The test compares the runs with p in 4..7 against those with p in 2, 3, 8, 9, 10.
    Supported: the optimum lies in 4..7, the test is significant, and the bootstrap puts the
    optimum in 4..7 in at least :data:`CONFIDENT_OPTIMUM` of the resamples (a flat top reaching
    past 7 is only partly the paper's finding).
    """
    claim = "The best number of parents lies between 4 and 7."
    by_p: dict[int, np.ndarray] = {}
    for p in sorted({r.parents for r in runs if r.parents >= 2}):
        by_p[p] = np.array([r.successful_robots / r.robots for r in runs if r.parents == p])
    if len(by_p) < 2:
        return Finding(3, claim, Verdict.NO_DATA, "fewer than two parent counts >= 2 finished")
    means = {p: float(v.mean()) for p, v in by_p.items()}
    best = max(means, key=lambda p: (means[p], -p))
    support = _optimum_support(by_p, resamples, seed)
    inside = [r for r in runs if r.parents in BEST_PARENTS]
    outside = [r for r in runs if r.parents >= 2 and r.parents not in BEST_PARENTS]
    comparison = compare(inside, outside, "p in 4..7 vs p in 2, 3, 8..10", expected=+1)
    details = [
        "mean share of successful robots per p: "
        + ", ".join(f"p={p}: {100 * m:.1f} %" for p, m in means.items()),
        (
            f"bootstrap: the optimum lies in 4..7 in {100 * support:.1f} % of {resamples} resamples"
            if not math.isnan(support)
            else "bootstrap: not computed, some p has a single finished run"
        ),
    ]
    per_set: dict[tuple[str, str, bool], dict[int, list[float]]] = {}
    for r in runs:
        if r.parents >= 2:
            shares = per_set.setdefault((r.task, r.recombination, r.memory_genome), {})
            shares.setdefault(r.parents, []).append(r.successful_robots / r.robots)
    for (task, recombination, memory_genome), shares in sorted(per_set.items()):
        set_means = {p: float(np.mean(v)) for p, v in shares.items()}
        top = max(set_means, key=lambda p, m=set_means: (m[p], -p))  # type: ignore[misc]
        details.append(
            f"{'MG' if memory_genome else 'no MG'}, {TASK_LABELS.get(task, task)}, "
            f"{recombination}: best p = {top} ({100 * set_means[top]:.1f} %)"
        )
    in_range = best in BEST_PARENTS
    significant = comparison.verdict is Verdict.SUPPORTED
    if in_range and significant and support >= CONFIDENT_OPTIMUM:
        verdict = Verdict.SUPPORTED
    elif in_range or significant:
        verdict = Verdict.PARTLY
    elif comparison.verdict is Verdict.CONTRADICTED:
        verdict = Verdict.CONTRADICTED
    else:
        verdict = Verdict.INCONCLUSIVE
    summary = (
        f"the share of successful robots peaks at p = {best} ({100 * means[best]:.1f} %); "
        f"p in 4..7 vs the rest: Mann-Whitney p = {format_p(comparison.u_p)}, "
        f"r = {comparison.rank_biserial:+.2f}"
    )
    return Finding(3, claim, verdict, summary, (comparison,), tuple(details))


def _optimum_support(by_p: dict[int, np.ndarray], resamples: int, seed: int) -> float:
    """How often the p with the highest mean share lies in 4..7 when the runs of each p are
    resampled (scipy's ``bootstrap``, each p's runs on their own); NaN if some p has one run."""
    if any(len(shares) < 2 for shares in by_p.values()):
        return math.nan
    ps = np.array(list(by_p), dtype=float)  # scipy takes quantiles of a float statistic

    def best_p(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
        # The first p of the highest mean, as max() picks the point estimate's optimum.
        return ps[np.argmax(np.stack([s.mean(axis=axis) for s in samples]), axis=0)]

    result = stats.bootstrap(
        tuple(by_p.values()),
        best_p,
        vectorized=True,
        n_resamples=resamples,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    best = result.bootstrap_distribution
    return float(np.mean((best >= BEST_PARENTS.start) & (best < BEST_PARENTS.stop)))


def _judge(number: int, claim: str, comparisons: list[Comparison]) -> Finding:
    adjusted = holm([c.u_p for c in comparisons])
    judged = tuple(replace(c, adjusted_p=p) for c, p in zip(comparisons, adjusted, strict=True))
    verdicts = [c.verdict for c in judged if c.verdict is not Verdict.NO_DATA]
    if not verdicts:
        return Finding(number, claim, Verdict.NO_DATA, "no set has runs in both groups", judged)
    supported = verdicts.count(Verdict.SUPPORTED)
    contradicted = verdicts.count(Verdict.CONTRADICTED)
    expected = sum(c.direction == c.expected for c in judged if c.verdict is not Verdict.NO_DATA)
    if contradicted:
        verdict = Verdict.CONTRADICTED
    elif supported == len(verdicts) == len(judged):
        verdict = Verdict.SUPPORTED
    elif supported:
        verdict = Verdict.PARTLY
    else:
        verdict = Verdict.INCONCLUSIVE
    summary = (
        f"{supported} of {len(judged)} comparisons significant in the expected direction, "
        f"{contradicted} against it (Holm-corrected Mann-Whitney, alpha {ALPHA}); "
        f"{expected} of {len(verdicts)} point the expected way"
    )
    if len(verdicts) < len(judged):
        summary += f"; {len(judged) - len(verdicts)} without data"
    return Finding(number, claim, verdict, summary, judged)


def format_p(p: float) -> str:
    """A p-value as text: two significant digits, scientific below 1e-4, "n/a" for NaN."""
    if math.isnan(p):
        return "n/a"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def _ratio(value: float) -> str:
    if math.isnan(value):
        return "n/a"
    return "inf" if math.isinf(value) else f"{value:.2f}"
