from __future__ import annotations

import numpy as np
import pytest

from marbctl.engine.result import SNAPSHOT_DTYPE
from marbctl.model.automaton import Automaton
from marbctl.report.groups import (
    Group,
    GroupRule,
    WindowCounts,
    classify,
    classify_run,
    classify_trajectory,
    count_groups,
    has_move_and_turn,
    median_step,
    window_counts,
)

MOVER_TURNER = Automaton.from_json(
    {
        "initial": 1,
        "states": [
            {"id": 1, "op": "Move", "par": 255, "transitions": [{"to": 2, "cond": "h2 >= 30"}]},
            {"id": 2, "op": "TurnRight", "par": 90, "transitions": [{"to": 1, "cond": "h2 < 30"}]},
        ],
    }
)
# A Turn state exists but cannot be reached: structurally trivial (§4).
MOVER_ONLY = Automaton.from_json(
    {
        "initial": 1,
        "states": [
            {"id": 1, "op": "Move", "par": 255, "transitions": []},
            {"id": 2, "op": "TurnLeft", "par": 90, "transitions": [{"to": 1, "cond": "true"}]},
        ],
    }
)
EMPTY = Automaton.from_json({"initial": None, "states": []})


def test_structural_test_follows_reachability() -> None:
    assert has_move_and_turn(MOVER_TURNER) == (True, True)
    assert has_move_and_turn(MOVER_ONLY) == (True, False)
    assert has_move_and_turn(EMPTY) == (False, False)


@pytest.mark.parametrize(
    ("counts", "automaton", "group"),
    [
        (WindowCounts(10_000, 10, 0, 9_000, 400.0), MOVER_TURNER, Group.COLLISION_AVOIDANCE),
        (WindowCounts(10_000, 10, 3, 9_000, 400.0), MOVER_TURNER, Group.ALTRUISTIC),
        # Small circles across the gate line: egoistic, however little it roams.
        (WindowCounts(10_000, 400, 120, 6_000, 30.0), MOVER_TURNER, Group.EGOISTIC),
        (WindowCounts(10_000, 400, 3, 6_000, 400.0), MOVER_TURNER, Group.TRIVIAL),  # into walls
        (WindowCounts(10_000, 0, 0, 500, 400.0), MOVER_TURNER, Group.TRIVIAL),  # turns in place
        # Moves half the time without a collision, but in a 46 mm circle: it goes nowhere.
        (WindowCounts(10_000, 0, 0, 5_000, 40.0), MOVER_TURNER, Group.TRIVIAL),
        (WindowCounts(10_000, 0, 0, 9_000, 400.0), MOVER_ONLY, Group.TRIVIAL),
        (WindowCounts(10_000, 0, 0, 0, 0.0), EMPTY, Group.TRIVIAL),
    ],
)
def test_the_rule_in_order(counts: WindowCounts, automaton: Automaton, group: Group) -> None:
    assert classify(counts, automaton) is group


def test_thresholds_are_settings() -> None:
    counts = WindowCounts(10_000, 10, 30, 9_000, 120.0)  # 3 passes per 1000 cycles
    assert classify(counts, MOVER_TURNER) is Group.ALTRUISTIC
    assert classify(counts, MOVER_TURNER, GroupRule(egoistic_passes=2.5)) is Group.EGOISTIC
    assert classify(counts, MOVER_TURNER, GroupRule(min_step=150.0)) is Group.TRIVIAL


def test_median_step_is_the_median_distance_between_consecutive_positions() -> None:
    assert median_step(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 4.0], [3.0, 14.0]])) == 5.0
    assert median_step(np.array([[1.0, 2.0]])) == 0.0
    assert median_step(np.zeros((0, 2))) == 0.0


def _snapshots(
    cycles: list[int], robots: int, rates: list[tuple[float, float, float]]
) -> np.ndarray:
    rows = np.zeros(len(cycles) * robots, dtype=SNAPSHOT_DTYPE)
    k = 0
    for n, c in enumerate(cycles):
        # Every record 500 mm further along x than the last, then back: a robot that roams.
        x = 100.0 + 500.0 * (n % 2)
        for r in range(robots):
            collisions, passes, moving = rates[r]
            rows[k] = (
                c,
                r,
                1.0,
                np.nan,
                2,
                2,
                2,
                x,
                100.0,
                0.0,
                int(collisions * c),
                int(passes * c),
                int(moving * c),
                int(collisions * c),
                0,
                0,
            )
            k += 1
    return rows


def test_window_counts_take_the_difference_of_cumulative_records() -> None:
    snaps = _snapshots([1000 * i for i in range(1, 81)], 2, [(0.001, 0.0, 0.9), (0.0, 0.01, 0.5)])
    counts = window_counts(snaps, 2, 10_000)
    assert counts[0] == WindowCounts(10_000, 10, 0, 9_000, 500.0)
    assert counts[1] == WindowCounts(10_000, 0, 100, 5_000, 500.0)
    groups = classify_run(snaps, [MOVER_TURNER, MOVER_TURNER])
    assert groups == [Group.COLLISION_AVOIDANCE, Group.EGOISTIC]
    assert count_groups(groups + [None]) == {
        Group.TRIVIAL: 0,
        Group.COLLISION_AVOIDANCE: 1,
        Group.ALTRUISTIC: 0,
        Group.EGOISTIC: 1,
    }


def test_a_run_shorter_than_the_window_counts_from_its_start() -> None:
    snaps = _snapshots([1000, 2000], 1, [(0.0, 0.002, 0.8)])
    assert window_counts(snaps, 1, 10_000) == [WindowCounts(2000, 0, 4, 1600, 500.0)]
    assert window_counts(snaps[:0], 1, 10_000) == [WindowCounts(0, 0, 0, 0, 0.0)]


def test_the_median_step_covers_the_window_only() -> None:
    snaps = _snapshots([1000 * i for i in range(1, 21)], 1, [(0.0, 0.0, 0.5)])
    # Still from cycle 10,000 on: the roaming before the window does not count.
    snaps["x"][snaps["cycle"] >= 10_000] = 300.0
    [counts] = window_counts(snaps, 1, 10_000)
    assert counts.median_step == 0.0
    assert classify(counts, MOVER_TURNER) is Group.TRIVIAL


def test_missing_robots_are_an_error() -> None:
    snaps = _snapshots([1000], 2, [(0, 0, 0), (0, 0, 0)])
    with pytest.raises(ValueError, match="expected robots 0..2"):
        window_counts(snaps, 3, 1000)


def test_classify_trajectory_uses_the_whole_replay() -> None:
    poses = np.zeros((2001, 3, 3))
    poses[:, :, 0] = np.linspace(0.0, 1000.0, 2001)[:, None]  # 500 mm per 1000 cycles
    poses[:, 2, 0] = 200.0 + 20.0 * np.sin(np.arange(2001))  # jiggles on the spot
    groups = classify_trajectory(
        poses, [0, 50, 0], [0, 0, 0], [1800, 1800, 1800], [MOVER_TURNER] * 3, 1000
    )
    assert groups == [Group.COLLISION_AVOIDANCE, Group.TRIVIAL, Group.TRIVIAL]
