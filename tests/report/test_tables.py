from __future__ import annotations

import importlib
import inspect
import math
import pkgutil

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.report.tables import (
    PUBLISHED_SETS,
    ReportRun,
    SetKey,
    cluster_bootstrap,
    discovery_of,
    published_positive_share,
    setting_effects,
    success_tables,
    summarize,
    traffic_of,
    wilson,
)


def test_wilson_matches_the_textbook_value() -> None:
    # 10 of 20 at 95 %: 0.2993 .. 0.7007 (Wilson 1927; Newcombe 1998, Table I).
    p = wilson(10, 20)
    assert p.estimate == 0.5
    assert p.low == pytest.approx(0.2993, abs=1e-4)
    assert p.high == pytest.approx(0.7007, abs=1e-4)


def test_wilson_ends_are_exact_at_zero_and_all() -> None:
    assert wilson(0, 26).low == 0.0 and wilson(0, 26).high == pytest.approx(0.1288, abs=1e-4)
    assert wilson(26, 26).high == 1.0 and wilson(26, 26).low < 1.0


@given(st.integers(0, 300).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
@settings(max_examples=60, deadline=None)
def test_wilson_interval_contains_the_estimate(kn: tuple[int, int]) -> None:
    k, n = kn
    p = wilson(k, n)
    if n == 0:
        assert math.isnan(p.estimate)
    else:
        assert 0.0 <= p.low <= p.estimate <= p.high <= 1.0


def test_wilson_refuses_impossible_counts() -> None:
    with pytest.raises(ValueError, match="successes <= trials"):
        wilson(5, 4)


def textbook_wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The Wilson score interval by its closed form (Newcombe 1998, method 3)."""
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return (0.0 if k == 0 else centre - half, 1.0 if k == n else centre + half)


@given(st.integers(1, 2500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
@settings(max_examples=200, deadline=None)
def test_wilson_is_the_closed_form(kn: tuple[int, int]) -> None:
    k, n = kn
    low, high = textbook_wilson(k, n)
    p = wilson(k, n)
    assert p.low == pytest.approx(low, abs=1e-12) and p.high == pytest.approx(high, abs=1e-12)
    if k == 0:
        assert p.low == 0.0
    if k == n:
        assert p.high == 1.0


def by_hand_bootstrap(k: np.ndarray, n: np.ndarray, seed: int = 0) -> tuple[float, float]:
    """The percentile bootstrap over clusters, resampled with numpy alone."""
    picks = np.random.default_rng(seed).integers(0, len(k), size=(2000, len(k)))
    ratios = k[picks].sum(axis=1) / n[picks].sum(axis=1)
    low, high = np.quantile(ratios, [0.025, 0.975])
    return float(low), float(high)


@pytest.mark.parametrize("clusters", [2, 3, 26, 234])
def test_cluster_bootstrap_is_the_same_resampling_by_scipy(clusters: int) -> None:
    # scipy draws the same indices from the same generator: the same interval up to rounding.
    rng = np.random.default_rng(clusters)
    n = rng.integers(20, 27, clusters)
    k = np.minimum(rng.integers(0, 27, clusters), n)
    low, high = by_hand_bootstrap(k, n)
    p = cluster_bootstrap(k, n)
    assert p.method == "bootstrap" and p.low < p.high
    assert p.low == pytest.approx(low, abs=1e-12) and p.high == pytest.approx(high, abs=1e-12)


def test_cluster_bootstrap_is_wider_than_treating_robots_as_independent() -> None:
    # All-or-nothing runs: 13 of 26 runs with every robot good. Robots are strongly clustered.
    successes = [26] * 13 + [0] * 13
    sizes = [26] * 26
    clustered = cluster_bootstrap(successes, sizes)
    naive = wilson(sum(successes), sum(sizes))
    assert clustered.estimate == naive.estimate == 0.5
    assert clustered.high - clustered.low > 2 * (naive.high - naive.low)
    assert clustered.method == "bootstrap"


def test_cluster_bootstrap_is_reproducible_and_falls_back_for_one_run() -> None:
    a = cluster_bootstrap([3, 20, 0, 26], [26] * 4)
    assert a == cluster_bootstrap([3, 20, 0, 26], [26] * 4)
    assert cluster_bootstrap([13], [26]) == wilson(13, 26)


def test_summary_ignores_unfinished_runs_except_in_the_total() -> None:
    runs = [
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            5,
            0,
            robots=26,
            successful_robots=20,
            mean_fitness=4.0,
        ),
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            5,
            1,
            robots=26,
            successful_robots=0,
            mean_fitness=0.0,
        ),
        ReportRun(True, "collision_avoidance", "trivial", 5, 2, status="pending"),
    ]
    s = summarize(runs)
    assert (s.runs_total, s.runs, s.successful_runs) == (3, 2, 1)
    assert (s.robots, s.successful_robots) == (52, 20)
    assert s.mean_fitness == 2.0
    assert s.robot_rate.estimate == pytest.approx(20 / 52)


def test_paper_set_numbers_follow_table_2() -> None:
    assert SetKey("", False, "collision_avoidance", "trivial").paper_set == 1
    assert SetKey("", True, "collision_avoidance", "trivial").paper_set == 2
    assert SetKey("", False, "gate_passing", "trivial").paper_set == 3
    assert SetKey("", True, "gate_passing", "cross").paper_set == 8
    assert SetKey("", True, "other", "cross").paper_set is None


def test_success_tables_of_the_paper_design(paper_runs: list[ReportRun]) -> None:
    tables = success_tables(paper_runs)
    assert tables.paper_design
    assert tables.progress == (2080, 2080)
    assert len(tables.cells) == 80 and len(tables.sets) == 8
    assert [row.key.paper_set for row in tables.sets] == list(range(1, 9))
    for row in tables.sets:
        assert row.summary.runs == 9 * 26  # p = 1 left out
        assert row.published == PUBLISHED_SETS[row.key.paper_set]
        diff = row.differences
        assert diff is not None
        assert diff[1] == pytest.approx(100 * row.summary.run_rate.estimate - row.published[1])
    pooled = sum(r.successful for r in paper_runs if r.parents >= 2)
    assert tables.overall.successful_runs == pooled
    assert tables.overall_differences is not None


def test_unfinished_experiment_reports_progress_and_is_not_the_paper_design() -> None:
    runs = [
        ReportRun(
            False,
            "gate_passing",
            "cross",
            p,
            s,
            status="finished" if s < 2 else "pending",
            robots=26 if s < 2 else 0,
            successful_robots=5 if s == 0 else 0,
        )
        for p in (1, 5)
        for s in range(4)
    ]
    tables = success_tables(runs)
    assert tables.progress == (4, 8)
    assert not tables.paper_design and tables.overall_differences is None
    assert [row.cell.parents for row in tables.cells] == [1, 5]
    assert tables.sets[0].summary.runs == 2 and tables.sets[0].key.paper_set == 7


def test_variants_are_separate_sets() -> None:
    runs = [
        ReportRun(
            True,
            "collision_avoidance",
            "trivial",
            5,
            s,
            robots=4,
            successful_robots=s % 2,
            varied=v,
        )
        for v in ((), (("contact", "slide"),))
        for s in range(3)
    ]
    tables = success_tables(runs)
    assert [row.key.variant for row in tables.sets] == ["", "contact=slide"]
    assert np.isclose(tables.sets[1].summary.run_rate.estimate, 1 / 3)


def _screening_runs() -> list[ReportRun]:
    """A 2 x 2 screening (a in x, y; b in 1, 2) at p = 5, plus p = 1 runs that must not count."""
    runs = []
    for a in ("y", "x"):
        for b in ("1", "2"):
            for seed in range(4):
                for parents in (1, 5):
                    runs.append(
                        ReportRun(
                            True,
                            "collision_avoidance",
                            "trivial",
                            parents,
                            seed,
                            robots=10,
                            # a = x succeeds in every run with 5 robots, a = y in none; b no matter.
                            successful_robots=5 if a == "x" and parents > 1 else 0,
                            varied=(("a", a), ("b", b), ("c", "z")),
                        )
                    )
    return runs


def test_setting_effects_pool_each_value_over_the_other_settings() -> None:
    effects = setting_effects(_screening_runs())
    # Values in the order the runs bring them; c has one value only and is left out.
    assert [(e.key, e.value) for e in effects] == [("a", "y"), ("a", "x"), ("b", "1"), ("b", "2")]
    by = {(e.key, e.value): e for e in effects}
    assert by["a", "x"].summary.runs == 8 and by["a", "x"].summary.run_rate.estimate == 1.0
    assert by["a", "y"].summary.successful_robots == 0
    for b in ("1", "2"):
        summary = by["b", b].summary
        assert summary.runs == 8 and summary.successful_runs == 4
        assert math.isclose(summary.robot_rate.estimate, 20 / 80)
    assert by["a", "x"].variants == {"a=x, b=1, c=z", "a=x, b=2, c=z"}
    assert success_tables(_screening_runs()).effects == effects


def test_no_effects_without_settings_beyond_the_paper_factors(paper_runs: list[ReportRun]) -> None:
    assert setting_effects(paper_runs) == []


def test_no_two_classes_of_the_package_share_a_name() -> None:
    # One vocabulary: the report's record of a run is not the store's RunRecord, nor its cell key
    # the experiment's Cell.
    import marbctl

    defined: dict[str, list[str]] = {}
    for info in pkgutil.walk_packages(marbctl.__path__, "marbctl."):
        if info.name.endswith("__main__"):
            continue
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if inspect.isclass(value) and value.__module__ == info.name:
                defined.setdefault(name, []).append(info.name)
    assert {"ReportRun", "RunRecord", "Cell", "CellKey"} <= set(defined)
    assert {n: m for n, m in defined.items() if len(m) > 1} == {}


def _recorded(k: int, first: int | None, parents: int = 5, robots: int = 26) -> ReportRun:
    last = None if first is None else (80_000 if k else first)
    return ReportRun(
        True,
        "collision_avoidance",
        "trivial",
        parents,
        0,
        robots=robots,
        successful_robots=k,
        first_positive=first,
        last_positive=last,
        last_record=80_000,
    )


def test_positive_share_in_successful_runs_is_their_mean_share() -> None:
    runs = [_recorded(26, 1000), _recorded(13, 5000), _recorded(0, None), _recorded(0, 2000)]
    share = summarize(runs).positive_in_successful
    assert share.estimate == pytest.approx((1 + 0.5) / 2) and share.trials == 52
    assert share.method == "bootstrap" and share.low < share.estimate < share.high
    assert summarize([_recorded(0, None)]).positive_in_successful.trials == 0


def test_the_papers_share_in_a_successful_run_is_its_robots_over_its_runs() -> None:
    assert published_positive_share(PUBLISHED_SETS[1]) == pytest.approx(79.48, abs=0.01)
    shares = [published_positive_share(PUBLISHED_SETS[n]) for n in range(1, 9)]
    assert [round(s, 1) for s in shares] == [79.5, 88.0, 84.4, 83.4, 81.2, 89.1, 78.0, 84.0]
    assert published_positive_share(None) is None


def test_discovery_quartiles_count_the_runs_that_never_discover_as_latest() -> None:
    times = [1000, 2000, 3000, None]
    d = discovery_of([_recorded(1 if t == 1000 else 0, t) for t in times])
    assert d.runs == 4 and d.quartiles == (1000, 2000, 3000)
    assert d.never.estimate == 0.25 and d.never.method == "wilson"
    # Failed runs: one never had a positive robot, two had one and lost it.
    assert (d.failed, d.failed_never, d.failed_lost) == (3, 1, 2)
    mostly_never = discovery_of([_recorded(0, 7000)] + [_recorded(0, None)] * 3)
    assert mostly_never.quartiles == (7000, None, None)


def test_runs_without_known_records_have_no_discovery() -> None:
    unknown = ReportRun(True, "collision_avoidance", "trivial", 5, 0, robots=26)
    pending = ReportRun(True, "collision_avoidance", "trivial", 5, 1, status="pending")
    d = discovery_of([unknown, pending])
    assert d.runs == 0 and d.quartiles == (None, None, None) and d.failed == 0


def _traffic_run(
    seed: int, good: int, matings: int | None, received: int | None, received_good: int | None
) -> ReportRun:
    return ReportRun(
        True,
        "gate_passing",
        "cross",
        4,
        seed,
        robots=10,
        successful_robots=good,
        cycles=5000,
        matings=matings,
        genome_bytes=received,
        successful_genome_bytes=received_good,
    )


def test_traffic_pools_the_robots_of_the_finished_runs() -> None:
    runs = [
        _traffic_run(0, 4, 250, 90_000, 40_000),
        _traffic_run(1, 0, 150, 30_000, 0),
        ReportRun(True, "gate_passing", "cross", 4, 2, status="pending", cycles=5000),
    ]
    t = traffic_of(runs)
    assert (t.robots, t.robot_cycles, t.successful_robots) == (20, 100_000, 4)
    assert t.matings_per_robot == 400 / 20
    assert t.matings_per_1000 == 1000 * 400 / 100_000
    assert t.kb_per_robot == 120_000 / 1000 / 20
    assert t.kb_per_successful_robot == 40_000 / 1000 / 4
    assert summarize(runs).traffic == t


def test_traffic_is_not_recorded_if_one_run_did_not_record_it() -> None:
    t = traffic_of([_traffic_run(0, 4, 250, 90_000, 40_000), _traffic_run(1, 3, None, None, None)])
    assert t.matings is None and t.genome_bytes is None and t.successful_genome_bytes is None
    assert t.matings_per_robot is None and t.matings_per_1000 is None
    assert t.kb_per_robot is None and t.kb_per_successful_robot is None


def test_traffic_per_successful_robot_is_undefined_without_one() -> None:
    t = traffic_of([_traffic_run(0, 0, 250, 90_000, 0)])
    assert t.kb_per_robot == 9.0 and math.isnan(t.kb_per_successful_robot or 0.0)
    assert math.isnan(traffic_of([]).matings_per_robot or 0.0)
