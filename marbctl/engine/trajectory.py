"""What a replay returns: a swarm with fixed automata, no evolution, recorded cycle by cycle."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trajectory:
    """A swarm's motion over ``cycles`` cycles with fixed genomes (no mutation or reproduction).

    Both engines (the compiled kernel and the pymunk reference) return this, so they can be
    compared value for value.

    Attributes:
        poses: (cycles + 1, robots, 3) float64: x mm, y mm, heading degrees; row 0 is the start.
        sensors: (cycles, robots, 7) uint8: the readings h1..h7 of each cycle, taken before motion.
        states: (cycles, robots) int32: each robot's state id after that cycle's step, 0 for none.
        fitness: (robots,) float64: fitness at the end, snapshots and evaporation applied as in a
            run.
        collisions: (robots,) int64: collisions counted over the replay.
        gate_passes: (robots,) int64: gate passes over the replay.
        moving_cycles: (robots,) int64: cycles in which the robot actually moved.
        blocked_cycles: (robots,) int64: cycles in which the robot's step was blocked (whatever
            the ``collision_count`` rule counts as a collision).
    """

    poses: np.ndarray
    sensors: np.ndarray
    states: np.ndarray
    fitness: np.ndarray
    collisions: np.ndarray
    gate_passes: np.ndarray
    moving_cycles: np.ndarray
    blocked_cycles: np.ndarray
