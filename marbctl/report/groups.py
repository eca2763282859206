"""Behaviour groups: an automated version of the paper's §5.4 classification of evolved robots.

The paper sorted successful behaviours by hand into (1) Collision Avoidance, (2) "altruistic" Gate
Passing with Collision Avoidance and (3) "egoistic" Gate Passing, and asked for an objective
method. This module classifies every robot of a final population into those three groups or
"trivial", from what a run records: the cumulative collisions, gate passes and moving cycles of
the snapshots over the last part of the run, the positions recorded there, and the automaton's
reachable Move and Turn states. The rule, applied in this order (:class:`GroupRule` holds the
thresholds; docs/report.md explains them):

1. trivial: the automaton has no reachable Move state or no reachable Turn state (the paper's §4
   structural test), or the robot moved in less than ``min_moving_share`` of the window's cycles;
2. egoistic Gate Passing: at least ``egoistic_passes`` gate passes per 1000 cycles (driving
   through the gate back and forth, whatever the collisions);
3. trivial: more than ``max_collisions`` collisions per 1000 cycles (moving, but not avoiding);
4. trivial: its recorded positions in the window lie a median of less than ``min_step`` mm apart
   from one record to the next (it moves, but in place: a small circle or back and forth on the
   spot, never driving anywhere);
5. altruistic Gate Passing: at least one gate pass in the window (occasional passes, with
   collision avoidance);
6. Collision Avoidance: everything else (driving through the field, few collisions, no gate
   pass).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from marbctl.model.automaton import Automaton, Command


class Group(StrEnum):
    """A behaviour group (the paper's §5.4 groups plus "trivial")."""

    TRIVIAL = "trivial"
    COLLISION_AVOIDANCE = "collision_avoidance"
    ALTRUISTIC = "altruistic_gate_passing"
    EGOISTIC = "egoistic_gate_passing"


GROUP_LABELS = {
    Group.TRIVIAL: "trivial",
    Group.COLLISION_AVOIDANCE: "Collision Avoidance",
    Group.ALTRUISTIC: "altruistic Gate Passing",
    Group.EGOISTIC: "egoistic Gate Passing",
}


@dataclass(frozen=True)
class GroupRule:
    """The thresholds of the classification (see the module docstring for the order).

    Attributes:
        window: cycles at the end of the run the counts are taken over (the whole run if shorter).
        min_moving_share: fewer moving cycles than this share of the window is standing still or
            turning in place.
        max_collisions: collisions per 1000 cycles above which a mover is not avoiding. A snapshot
            gives at most +1 per 50 cycles and a collision costs 3, so above about 6.7 per 1000
            cycles even a robot moving all the time loses fitness; 5 leaves a margin.
        egoistic_passes: gate passes per 1000 cycles from which passing is the behaviour itself.
            A robot crossing back and forth with small loops passes every 50-150 cycles, one that
            follows the walls and passes now and then (Fig. 14) about once per 1000 or more.
        min_step: mm; a robot whose consecutive recorded positions (``record_interval`` cycles
            apart) lie a median of less than this apart stays in place. Alternating Move and Turn
            every cycle drives a circle of 46 mm, so its records lie at most 46 mm apart however
            far neighbours or a short-lived mutant push it now and then; a robot that drives
            through the 1440 x 980 mm field is hundreds of mm from where it was 1000 cycles
            before. The median, not the largest distance, because those pushes move a circling
            robot by a few hundred mm once or twice a window.
    """

    window: int = 10_000
    min_moving_share: float = 0.2
    max_collisions: float = 5.0
    egoistic_passes: float = 4.0
    min_step: float = 100.0


DEFAULT_RULE = GroupRule()


@dataclass(frozen=True)
class WindowCounts:
    """A robot's counts over a window of cycles.

    Attributes:
        cycles: the window's length in cycles.
        collisions: collisions in the window.
        gate_passes: gate passes in the window.
        moving_cycles: cycles in which the robot moved.
        median_step: mm, the median distance between the robot's consecutive recorded positions
            in the window (:func:`median_step`); 0 with fewer than two positions.
    """

    cycles: int
    collisions: int
    gate_passes: int
    moving_cycles: int
    median_step: float

    @property
    def moving_share(self) -> float:
        """Share of the window's cycles in which the robot moved, 0..1."""
        return self.moving_cycles / self.cycles if self.cycles else 0.0

    def per_1000(self, count: int) -> float:
        """A count as a rate per 1000 cycles."""
        return 1000.0 * count / self.cycles if self.cycles else 0.0


def median_step(xy: np.ndarray) -> float:
    """The median distance between consecutive positions, mm.

    Args:
        xy: positions in time order, shape (n, 2), mm.

    Returns:
        The median of the n - 1 distances; 0 for fewer than two positions.
    """
    points = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if len(points) < 2:
        return 0.0
    return float(np.median(np.hypot(*np.diff(points, axis=0).T)))


def has_move_and_turn(automaton: Automaton) -> tuple[bool, bool]:
    """Whether a Move state and a Turn state are reachable from q0 (conditions ignored, §4)."""
    commands = {automaton.state(i).op for i in automaton.reachable()}
    return (Command.Move in commands, bool(commands & {Command.TurnLeft, Command.TurnRight}))


def classify(counts: WindowCounts, automaton: Automaton, rule: GroupRule = DEFAULT_RULE) -> Group:
    """The behaviour group of one robot from its window counts and its automaton."""
    has_move, has_turn = has_move_and_turn(automaton)
    if not (has_move and has_turn) or counts.moving_share < rule.min_moving_share:
        return Group.TRIVIAL
    if counts.per_1000(counts.gate_passes) >= rule.egoistic_passes:
        return Group.EGOISTIC
    if counts.per_1000(counts.collisions) > rule.max_collisions:
        return Group.TRIVIAL
    if counts.median_step < rule.min_step:
        return Group.TRIVIAL
    if counts.gate_passes > 0:
        return Group.ALTRUISTIC
    return Group.COLLISION_AVOIDANCE


def window_counts(snapshots: np.ndarray, robots: int, window: int) -> list[WindowCounts]:
    """Each robot's counts over the last ``window`` cycles recorded in a run's snapshots.

    The counters of the snapshots are cumulative from the start of the run, so a window is the
    difference of two records: the last one and the latest one at least ``window`` cycles
    earlier, or the start of the run (all counts 0 at cycle 0) when the run is shorter. The
    median step is taken over the positions recorded from the first of those records to the
    last.

    Args:
        snapshots: a structured array of ``SNAPSHOT_DTYPE``, shape (records,).
        robots: the swarm size.
        window: the window's length in cycles.

    Raises:
        ValueError: the snapshots lack a robot.
    """
    if len(snapshots) == 0:
        return [WindowCounts(0, 0, 0, 0, 0.0) for _ in range(robots)]
    cycles = np.unique(snapshots["cycle"])
    end = int(cycles[-1])
    earlier = cycles[cycles <= end - window]
    start = int(earlier[-1]) if len(earlier) else 0
    last = _by_robot(snapshots[snapshots["cycle"] == end], robots, end)
    if start == 0:
        first = np.zeros(
            robots, dtype=[(n, np.int64) for n in ("collisions", "gate_passes", "moving_cycles")]
        )
    else:
        first = _by_robot(snapshots[snapshots["cycle"] == start], robots, start)
    inside = snapshots[snapshots["cycle"] >= start]
    return [
        WindowCounts(
            cycles=end - start,
            collisions=int(last["collisions"][i] - first["collisions"][i]),
            gate_passes=int(last["gate_passes"][i] - first["gate_passes"][i]),
            moving_cycles=int(last["moving_cycles"][i] - first["moving_cycles"][i]),
            median_step=median_step(_positions(inside, i)),
        )
        for i in range(robots)
    ]


def _positions(snapshots: np.ndarray, robot: int) -> np.ndarray:
    rows = snapshots[snapshots["robot"] == robot]
    return np.stack([rows["x"], rows["y"]], axis=1)


def _by_robot(rows: np.ndarray, robots: int, cycle: int) -> np.ndarray:
    ordered = rows[np.argsort(rows["robot"])]
    if len(ordered) != robots or np.any(ordered["robot"] != np.arange(robots)):
        raise ValueError(
            f"snapshots at cycle {cycle}: expected robots 0..{robots - 1}, got "
            f"{sorted(ordered['robot'].tolist())}"
        )
    return ordered


def classify_run(
    snapshots: np.ndarray, genomes: Sequence[Automaton], rule: GroupRule = DEFAULT_RULE
) -> list[Group]:
    """The group of every robot of a final population.

    Args:
        snapshots: the run's snapshots (``SNAPSHOT_DTYPE``), shape (records,).
        genomes: the final genome of each robot, in robot order.
        rule: the thresholds.
    """
    counts = window_counts(snapshots, len(genomes), rule.window)
    return [classify(c, g, rule) for c, g in zip(counts, genomes, strict=True)]


def classify_trajectory(
    poses: np.ndarray,
    collisions: Sequence[int] | np.ndarray,
    gate_passes: Sequence[int] | np.ndarray,
    moving_cycles: Sequence[int] | np.ndarray,
    genomes: Sequence[Automaton],
    record_interval: int,
    rule: GroupRule = DEFAULT_RULE,
) -> list[Group]:
    """The group of every robot of a replay, its whole length taken as the window.

    Args:
        poses: (cycles + 1, robots, 3) as a replay records them (x mm, y mm, heading degrees).
        collisions: per robot, collisions over the replay.
        gate_passes: per robot, gate passes over the replay.
        moving_cycles: per robot, cycles in which it moved.
        genomes: each robot's automaton.
        record_interval: cycles between the positions the median step is taken over, as a run
            records them (``Settings.record_interval``), so that a replay is judged as a run is.
        rule: the thresholds.
    """
    cycles = poses.shape[0] - 1
    sampled = poses[::record_interval, :, :2]
    return [
        classify(WindowCounts(cycles, int(c), int(g), int(m), median_step(sampled[:, r])), a, rule)
        for r, (c, g, m, a) in enumerate(
            zip(collisions, gate_passes, moving_cycles, genomes, strict=True)
        )
    ]


def count_groups(groups: Sequence[Group | str | None]) -> dict[Group, int]:
    """How many robots fall into each group (every group present, unclassified ones left out)."""
    counts = dict.fromkeys(Group, 0)
    for g in groups:
        if g is not None:
            counts[Group(g)] += 1
    return counts
