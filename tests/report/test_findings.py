from __future__ import annotations

import math

import numpy as np
import pytest

from marbctl.report.findings import Verdict, _optimum_support, compare, findings, holm
from marbctl.report.tables import ReportRun
from tests.report.conftest import make_runs


def _runs(n: int, good: int, k: int = 20, **factors: object) -> list[ReportRun]:
    base = dict(memory_genome=True, task="collision_avoidance", recombination="trivial", parents=5)
    base.update(factors)
    return [
        ReportRun(**base, seed=i, robots=26, successful_robots=k if i < good else 0)
        for i in range(n)
    ]  # type: ignore[arg-type]


def test_compare_reports_both_tests_with_effect_sizes() -> None:
    c = compare(_runs(26, 24), _runs(26, 6), "a vs b", expected=+1)
    assert c.runs_a == c.runs_b == 26
    assert c.run_rate_a == pytest.approx(24 / 26) and c.run_rate_b == pytest.approx(6 / 26)
    assert c.u_p < 1e-4 and c.fisher_p < 1e-4
    assert c.rank_biserial == pytest.approx(2 * c.u_statistic / 26**2 - 1)
    assert 0.5 < c.rank_biserial <= 1
    assert c.odds_ratio > 10 and c.rate_difference == pytest.approx(18 / 26)
    assert c.verdict is Verdict.SUPPORTED
    assert "Fisher p" in c.describe() and "rank-biserial" in c.describe()


def test_compare_against_the_expectation_and_without_evidence() -> None:
    assert compare(_runs(26, 2), _runs(26, 25), "x", expected=+1).verdict is Verdict.CONTRADICTED
    same = compare(_runs(10, 0), _runs(10, 0), "x", expected=+1)
    assert same.u_p == 1.0 and same.rank_biserial == 0.0 and same.verdict is Verdict.INCONCLUSIVE
    assert compare([], _runs(3, 1), "x", expected=1).verdict is Verdict.NO_DATA


def test_holm_is_monotone_and_keeps_order() -> None:
    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    adjusted = holm([0.2, math.nan])
    assert adjusted[0] == 0.2 and math.isnan(adjusted[1])


def test_paper_shaped_data_support_all_four_findings(paper_runs: list[ReportRun]) -> None:
    result = {f.number: f for f in findings(paper_runs)}
    assert result[1].verdict is Verdict.SUPPORTED, result[1].summary
    assert result[2].verdict is Verdict.SUPPORTED
    assert result[3].verdict is Verdict.SUPPORTED, result[3].summary
    assert len(result[1].comparisons) == len(result[4].comparisons) == 4
    # Cross vs trivial: +0.05 with MG is too small to be significant at 26 x 9 runs, -0.15
    # without is large; the finding is therefore only partly supported.
    assert result[4].verdict in (Verdict.PARTLY, Verdict.SUPPORTED)
    assert any("best p =" in line for line in result[3].details)


def test_reversed_data_contradict_the_findings() -> None:
    def reversed_rate(mg: bool, task: str, recombination: str, p: int) -> float:
        rate = 0.9 if not mg else 0.2
        if recombination == "cross":
            rate += -0.3 if mg else 0.05
        return max(0.0, min(1.0, rate if p in (1, 2, 10) else rate - 0.15))

    result = {f.number: f for f in findings(make_runs(reversed_rate, seeds=20))}
    assert result[1].verdict is Verdict.CONTRADICTED
    assert result[2].verdict is Verdict.CONTRADICTED  # p = 1 succeeds as often as the rest
    assert result[3].verdict in (Verdict.CONTRADICTED, Verdict.INCONCLUSIVE)


def test_single_parent_success_is_partly_supported_when_rare() -> None:
    # 2 of 40 runs with 20 of 26 robots: 3.8 % of robots, but too few runs to bound it below 5 %.
    runs = _runs(40, 2, parents=1) + _runs(40, 36, parents=5)
    finding = {f.number: f for f in findings(runs)}[2]
    assert finding.verdict is Verdict.PARTLY and "in 2 of 40 runs" in finding.summary


def _slightly_positive(n: int, every: int, parents: int = 1) -> list[ReportRun]:
    """Runs of which every ``every``-th has one or two positive robots of 26 (p = 1's lucky
    robots: negative fitness counts as 0, so a chart of them is "still slightly positive")."""
    return [
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            parents,
            i,
            robots=26,
            successful_robots=(1 + i % 2) if i % every == 0 else 0,
        )
        for i in range(n)
    ]


def test_a_slightly_positive_single_parent_supports_the_finding_as_stated() -> None:
    # 208 runs with p = 1 as in the paper's design, a third of them with a lucky robot: 1.9 % of
    # robots and 33 % of runs succeed, which "p = 1 never succeeds" read literally would deny.
    runs = _slightly_positive(208, 3) + _runs(234, 200, parents=5)
    finding = {f.number: f for f in findings(runs)}[2]
    assert finding.claim == "p = 1 stays near zero and far below p >= 2."
    assert finding.verdict is Verdict.SUPPORTED, finding.summary
    assert "in 70 of 208 runs" in finding.summary and "below 5 %" in finding.summary
    assert any(
        line.startswith("MG, Collision Avoidance, trivial: p = 1") for line in finding.details
    )


def test_a_single_parent_far_from_zero_contradicts_the_finding() -> None:
    # p = 1 at about a fifth of the robots is significantly below p >= 2 but not near zero.
    runs = _runs(100, 25, parents=1) + _runs(100, 95, k=26, parents=5)
    finding = {f.number: f for f in findings(runs)}[2]
    assert finding.comparisons[0].verdict is Verdict.SUPPORTED
    assert finding.verdict is Verdict.CONTRADICTED, finding.summary


def test_near_zero_everywhere_is_only_partly_the_finding() -> None:
    runs = _slightly_positive(208, 3) + _slightly_positive(208, 2, parents=5)
    assert {f.number: f for f in findings(runs)}[2].verdict is Verdict.PARTLY


def test_too_few_runs_without_success_say_nothing() -> None:
    # No successful robot in 10 runs bounds the share only below 28 % (Wilson over runs).
    runs = _runs(10, 0, parents=1) + _runs(30, 3, parents=5)
    finding = {f.number: f for f in findings(runs)}[2]
    assert finding.verdict is Verdict.INCONCLUSIVE, finding.summary
    assert "upper bound 27.8 %" in finding.summary


def test_findings_without_data() -> None:
    result = findings(_runs(5, 5))
    assert result[0].verdict is Verdict.NO_DATA
    assert result[1].verdict is Verdict.NO_DATA
    assert result[2].verdict is Verdict.NO_DATA


def test_a_flat_top_reaching_past_seven_is_only_partly_the_best_p_finding() -> None:
    # Success rises to p = 5 and stays there: the optimum may land anywhere in 5..10, so the
    # bootstrap cannot place it in 4..7 with confidence, whatever the test says.
    def rising(memory_genome: bool, task: str, recombination: str, parents: int) -> float:
        return 0.0 if parents == 1 else min(0.2 * (parents - 1), 0.8)

    result = findings(make_runs(rising, seeds=26))[2]
    assert result.number == 3
    assert result.verdict is Verdict.PARTLY


def by_hand_optimum_support(by_p: dict[int, np.ndarray], resamples: int, seed: int) -> float:
    """Finding 3's bootstrap with numpy alone: resample each p's runs, count optima in 4..7."""
    rng = np.random.default_rng(seed)
    ps = list(by_p)
    means = np.stack(
        [by_p[p][rng.integers(0, len(by_p[p]), size=(resamples, len(by_p[p])))].mean(1) for p in ps]
    )
    best = np.array(ps)[np.argmax(means, axis=0)]
    return float(np.mean((best >= 4) & (best <= 7)))


def test_the_best_p_bootstrap_is_the_same_resampling_by_scipy() -> None:
    # A flat top over p = 5..10, where the resampled optimum falls in 4..7 only some of the time.
    runs = make_runs(lambda mg, task, rec, p: min(0.2 * (p - 1), 0.8), seeds=10)
    by_p = {
        p: np.array([r.successful_robots / r.robots for r in runs if r.parents == p])
        for p in range(2, 11)
    }
    support = _optimum_support(by_p, 500, 3)
    assert 0.0 < support < 1.0
    assert support == by_hand_optimum_support(by_p, 500, 3)
    assert math.isnan(_optimum_support({2: np.array([0.5]), 5: np.array([0.1, 0.2])}, 50, 0))
