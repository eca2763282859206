"""Paired comparisons of two readings (marbctl.report.paired)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from marbctl.report.paired import (
    PairingError,
    Side,
    compare_sides,
    pair_runs,
    paired_row,
    parse_side,
    select,
    to_json,
    to_markdown,
)
from marbctl.report.tables import ReportRun
from marbctl.store.queries import Activity


def run(
    successful: int,
    seed: int = 0,
    parents: int = 5,
    memory_genome: bool = True,
    varied: tuple[tuple[str, str], ...] = (),
    status: str = "finished",
    run_id: int | None = None,
) -> ReportRun:
    return ReportRun(
        memory_genome,
        "collision_avoidance",
        "trivial",
        parents,
        seed=seed,
        status=status,
        robots=10,
        successful_robots=successful,
        mean_fitness=float(successful),
        run_id=run_id,
        varied=varied,
    )


def test_runs_pair_on_cell_and_seed_and_unfinished_runs_stay_unpaired() -> None:
    base = Side("a", [run(1, seed=1), run(2, seed=2), run(3, seed=3, parents=2)])
    other = Side(
        "b",
        [
            run(4, seed=2),
            run(5, seed=1),
            run(6, seed=3, parents=5),  # another cell: no partner
            run(0, seed=4, status="running"),
        ],
    )
    pairs, unpaired_base, unpaired_other = pair_runs(base, other)
    assert sorted((a.seed, a.successful_robots, b.successful_robots) for a, b in pairs) == [
        (1, 1, 5),
        (2, 2, 4),
    ]
    assert (unpaired_base, unpaired_other) == (1, 1)


def test_the_selected_settings_are_not_part_of_the_key_but_every_other_varied_one_is() -> None:
    runs = [
        run(k, seed=s, varied=(("memory_value", value), ("range", r)))
        for k, (s, value, r) in enumerate(
            (s, value, r) for s in (1, 2) for value in ("fitness", "earned") for r in ("60", "125")
        )
    ]
    base = Side("x:memory_value=fitness", select(runs, {"memory_value": "fitness"}))
    base = Side(base.label, base.runs, (("memory_value", "fitness"),))
    other = Side("x:memory_value=earned", select(runs, {"memory_value": "earned"}))
    other = Side(other.label, other.runs, (("memory_value", "earned"),))
    pairs, _, _ = pair_runs(base, other)
    assert len(pairs) == 4
    for a, b in pairs:
        assert a.seed == b.seed and dict(a.varied)["range"] == dict(b.varied)["range"]
        assert dict(a.varied)["memory_value"] == "fitness"
        assert dict(b.varied)["memory_value"] == "earned"


def test_a_side_with_two_runs_of_one_key_is_refused() -> None:
    # The other side selects on mating, so the base side's two variants share one key.
    runs = [run(1, varied=(("mating", "clock"),)), run(2, varied=(("mating", "encounter"),))]
    clock = Side("x:mating=clock", runs[:1], (("mating", "clock"),))
    with pytest.raises(PairingError, match="select one value"):
        pair_runs(Side("x", runs), clock)
    pairs, _, _ = pair_runs(Side("x:mating=encounter", runs[1:], (("mating", "encounter"),)), clock)
    assert len(pairs) == 1


def test_a_row_compares_the_pairs() -> None:
    base = [run(k, seed=i) for i, k in enumerate([0, 2, 5, 5, 7, 0, 10, 3])]
    other = [run(k, seed=i) for i, k in enumerate([3, 4, 5, 9, 7, 0, 10, 8])]
    row = paired_row("all", list(zip(base, other, strict=True)))
    diffs = 100 * (np.array([3, 4, 5, 9, 7, 0, 10, 8]) - [0, 2, 5, 5, 7, 0, 10, 3]) / 10
    assert row.pairs == 8 and row.identical == 4
    assert row.robots_base == pytest.approx(32 / 80)
    assert row.robots_other == pytest.approx(46 / 80)
    assert row.difference == pytest.approx(diffs.mean())
    assert row.low <= row.difference <= row.high and row.low >= 0
    assert row.wilcoxon_p == pytest.approx(stats.wilcoxon(diffs).pvalue)
    # Successful runs: base fails in seeds 0 and 5, other only in seed 5.
    assert (row.only_base, row.only_other) == (0, 1)
    assert row.runs_base == pytest.approx(6 / 8) and row.runs_other == pytest.approx(7 / 8)
    assert row.mcnemar_p == pytest.approx(1.0)


def test_identical_sides_differ_by_nothing() -> None:
    runs = [run(k, seed=i) for i, k in enumerate([0, 4, 9, 2])]
    row = paired_row("all", [(r, r) for r in runs])
    assert row.difference == 0 and row.low == 0 and row.high == 0
    assert row.wilcoxon_p == 1 and row.mcnemar_p == 1 and row.identical == 4


def test_an_empty_group_has_no_figures() -> None:
    row = paired_row("none", [])
    assert row.pairs == 0 and math.isnan(row.difference)


shares = st.lists(st.tuples(st.integers(0, 10), st.integers(0, 10)), min_size=1, max_size=30)


@settings(max_examples=50, deadline=None)
@given(shares)
def test_swapping_the_sides_negates_the_difference_and_keeps_the_tests(
    values: list[tuple[int, int]],
) -> None:
    pairs = [(run(a, seed=i), run(b, seed=i)) for i, (a, b) in enumerate(values)]
    forward = paired_row("f", pairs)
    backward = paired_row("b", [(b, a) for a, b in pairs])
    assert backward.difference == pytest.approx(-forward.difference)
    assert backward.low == pytest.approx(-forward.high)
    assert backward.high == pytest.approx(-forward.low)
    assert (backward.only_base, backward.only_other) == (forward.only_other, forward.only_base)
    assert backward.wilcoxon_p == pytest.approx(forward.wilcoxon_p)
    assert backward.mcnemar_p == pytest.approx(forward.mcnemar_p)
    assert forward.low <= forward.difference + 1e-9 and forward.difference <= forward.high + 1e-9


def test_the_comparison_has_an_overall_row_sets_parent_counts_and_guards() -> None:
    base_runs, other_runs = [], []
    for i, (mg, p) in enumerate((mg, p) for mg in (False, True) for p in (1, 2, 5)):
        for seed in range(3):
            base_runs.append(run(seed, seed=seed, parents=p, memory_genome=mg, run_id=100 + i))
            other_runs.append(run(seed + 1, seed=seed, parents=p, memory_genome=mg, run_id=i))
    guard = {r.run_id: Activity(1000, 400, 0, 10) for r in other_runs if r.run_id is not None}
    comparison = compare_sides(Side("a", base_runs), Side("b", other_runs, guard=guard))
    labels = [r.label for r in comparison.rows]
    assert labels == [
        "all, p >= 2",
        "set 1: no MG, Collision Avoidance, trivial",
        "set 2: MG, Collision Avoidance, trivial",
        "p = 1",
        "p = 2",
        "p = 5",
    ]
    assert comparison.rows[0].pairs == 12 and comparison.rows[0].difference == pytest.approx(10)
    assert comparison.guards[0].successful is None
    moving = comparison.guards[1].successful
    assert moving is not None and moving.moving_share == pytest.approx(0.4)
    document = to_markdown(comparison)
    assert "| set 2: MG, Collision Avoidance, trivial | 6 |" in document
    assert "## Exploit guard" in document and "| b | 40.0 | 1.0 |" in document
    data = to_json(comparison)
    assert data["rows"][0]["pairs"] == 12 and data["guard"][1]["successful_moving_share"] == 0.4


def test_sides_are_a_name_and_an_optional_selection() -> None:
    assert parse_side("paper2010") == ("paper2010", {})
    assert parse_side("memory_value:memory_value=earned, parents=5") == (
        "memory_value",
        {"memory_value": "earned", "parents": "5"},
    )
    for bad in (":a=b", "x:novalue", "x:=3"):
        with pytest.raises(PairingError, match="side"):
            parse_side(bad)
