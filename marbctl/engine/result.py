"""What one evolutionary run returns: final population, per-robot counts and recorded snapshots."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from marbctl.engine.settings import Settings
from marbctl.model.automaton import Automaton

#: One row per robot per recorded cycle (every ``record_interval`` cycles, after that cycle's
#: events). The counters are cumulative since the start of the run, so any window of a run is the
#: difference of two rows.
SNAPSHOT_DTYPE = np.dtype(
    [
        ("cycle", np.int64),
        ("robot", np.int32),
        ("fitness", np.float64),
        ("stored_fitness", np.float64),  # NaN where nothing is stored
        ("states", np.int32),
        ("transitions", np.int32),
        ("reachable", np.int32),
        ("x", np.float64),  # mm
        ("y", np.float64),  # mm
        ("heading", np.float64),  # degrees, counter-clockwise from +x
        ("collisions", np.int64),
        ("gate_passes", np.int64),
        ("moving_cycles", np.int64),
        ("blocked_cycles", np.int64),  # cycles with a blocked step, whatever collision_count says
        ("matings", np.int64),  # reproductions the robot received a child in
        ("genome_bytes", np.int64),  # bytes of genome received for them (marbctl.model.wire)
    ]
)


@dataclass(frozen=True)
class RunResult:
    """The outcome of one run of :func:`marbctl.engine.run_simulation`.

    Attributes:
        settings: the settings the run used.
        seed: the run's seed.
        fitness: final fitness per robot, shape (robots,).
        genomes: final genome per robot.
        memory_genomes: stored Memory Genome per robot (None where nothing is stored).
        memory_fitness: stored fitness per robot, NaN where nothing is stored, shape (robots,).
        collisions: collisions per robot over the whole run, shape (robots,).
        gate_passes: gate passes per robot over the whole run, shape (robots,).
        moving_cycles: cycles per robot in which it actually moved, shape (robots,).
        blocked_cycles: cycles per robot in which its step was blocked, shape (robots,).
        matings: reproductions per robot in which it received a child, shape (robots,).
        genome_bytes: bytes of genome per robot received for them in the wire encoding
            (marbctl.model.wire: the chosen parent's genome under trivial reproduction unless
            it is the robot's own, every other parent's under Cross), shape (robots,).
        snapshots: recorded population, a structured array of :data:`SNAPSHOT_DTYPE`.
    """

    settings: Settings
    seed: int
    fitness: np.ndarray
    genomes: tuple[Automaton, ...]
    memory_genomes: tuple[Automaton | None, ...]
    memory_fitness: np.ndarray
    collisions: np.ndarray
    gate_passes: np.ndarray
    moving_cycles: np.ndarray
    blocked_cycles: np.ndarray
    matings: np.ndarray
    genome_bytes: np.ndarray
    snapshots: np.ndarray

    @property
    def successful_robots(self) -> int:
        """Robots whose final fitness is positive (docs/spec.md §4: f >= 1 under int fitness)."""
        return int(np.count_nonzero(self.fitness > 0))

    @property
    def successful(self) -> bool:
        """A run is successful if at least one robot is."""
        return self.successful_robots > 0

    @property
    def mean_fitness(self) -> float:
        """Mean final fitness with negative fitness counted as 0 (§4 'Negative fitness')."""
        return float(np.mean(np.maximum(self.fitness, 0.0)))
