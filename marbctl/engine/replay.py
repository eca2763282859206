"""Replaying a swarm with fixed automata: no evolution, every cycle recorded.

The compiled kernel or, for cross-checking, the pymunk reference world runs the same control loop
(docs/model.md, "The engine") with fitness snapshots and evaporation as in a run, but no mutation,
reproduction or Memory Genome.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np

from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.engine.trajectory import Trajectory
from marbctl.errors import MarbctlError
from marbctl.model.automaton import Automaton
from marbctl.world.field import Field

Engine = Literal["kernel", "pymunk"]


class EngineError(MarbctlError, ValueError):
    """An unknown engine name."""


def simulate(
    field: Field,
    poses: np.ndarray,
    automata: Sequence[Automaton],
    settings: Settings,
    cycles: int,
    engine: Engine = "kernel",
) -> Trajectory:
    """Run a swarm for ``cycles`` cycles with fixed genomes and record every cycle.

    Args:
        field: the world.
        poses: (robots, 3) start poses: x mm, y mm, heading degrees.
        automata: one automaton per robot.
        settings: the run's settings (the Memory Genome is not used in a replay).
        cycles: number of cycles, >= 0.
        engine: "kernel" (the compiled engine) or "pymunk" (the reference world).

    Returns:
        The trajectory; both engines return the same fields.

    Raises:
        EngineError: ``engine`` is neither "kernel" nor "pymunk".
        ValueError: the poses are not (robots, 3) or there is not one automaton per robot.
    """
    if engine == "pymunk":
        from marbctl.engine.reference import simulate_reference

        return simulate_reference(field, poses, automata, settings, cycles)
    if engine != "kernel":
        raise EngineError(f"engine: expected 'kernel' or 'pymunk', got {engine!r}")
    start = np.asarray(poses, dtype=np.float64)
    if start.ndim != 2 or start.shape[1] != 3:
        raise ValueError(f"poses: expected shape (robots, 3), got {start.shape}")
    if cycles < 0:
        raise ValueError(f"cycles: expected a count >= 0, got {cycles}")
    swarm = Swarm(field, start, settings.model_copy(update={"memory_genome": False}), automata)
    n = start.shape[0]
    rec_poses = np.empty((cycles + 1, n, 3))
    rec_sensors = np.empty((cycles, n, 7), dtype=np.uint8)
    rec_states = np.empty((cycles, n), dtype=np.int32)
    rec_poses[0] = start
    if cycles > 0:
        swarm.run(1, cycles, rec_poses, rec_sensors, rec_states)
    return Trajectory(
        poses=rec_poses,
        sensors=rec_sensors,
        states=rec_states,
        fitness=swarm.fitness.copy(),
        collisions=swarm.collisions.copy(),
        gate_passes=swarm.gate_passes.copy(),
        moving_cycles=swarm.moving.copy(),
        blocked_cycles=swarm.blocked.copy(),
    )
