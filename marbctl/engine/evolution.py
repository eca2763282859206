"""One evolutionary run (docs/spec.md §3-§8): the kernel between genome events, events in Python.

The kernel runs each block of cycles up to the next cycle with a genome event or a population
record; snapshots, the Memory Genome's store and evaporation happen inside it (the genome is
constant within a block, so the store only needs to know *that* it happened). After the block
come that cycle's reproduction, Memory Genome restore and mutation (docs/spec.md §8), then the
record.
Every random draw comes from one generator seeded with the run's seed, in a fixed order
(placement, then per event robot by robot), so a run is a pure function of settings and seed.
"""

from __future__ import annotations

import gc
from collections.abc import Sequence

import numpy as np

from marbctl.engine.compile import reachable_count, transition_count
from marbctl.engine.result import SNAPSHOT_DTYPE, RunResult
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.model.automaton import Automaton
from marbctl.model.mutation import mutate
from marbctl.model.recombination import best_parent, cross_parent
from marbctl.world.field import load_field
from marbctl.world.placement import initial_poses


def parent_groups(poses: np.ndarray, p: int) -> np.ndarray:
    """Each robot's parent group: itself, then its p − 1 nearest robots (docs/spec.md §6).

    Args:
        poses: (robots, 3) x mm, y mm, heading degrees.
        p: group size (capped at the swarm size).

    Returns:
        (robots, p) int64 robot indices, the robot itself first, then by squared centre distance,
        ties by lower index.
    """
    x = poses[:, 0]
    y = poses[:, 1]
    d2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    np.fill_diagonal(d2, -1.0)
    return np.argsort(d2, axis=1, kind="stable")[:, : min(p, poses.shape[0])]


def _fitness_values(fitness: np.ndarray, integer: bool) -> list[float] | list[int]:
    if integer:
        return [int(f) for f in fitness]
    return [float(f) for f in fitness]


class _Run:
    """The state of one run between kernel blocks."""

    def __init__(self, settings: Settings, seed: int, genomes: Sequence[Automaton] | None) -> None:
        self.settings = settings
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        field = load_field(settings.field_name)
        poses = initial_poses(
            field,
            settings.robots,
            self.rng,
            clearance=settings.start_clearance,
            region=settings.start_region,
            radius=settings.body_radius,
        )
        self.swarm = Swarm(field, poses, settings, genomes)
        self.memory: list[Automaton | None] = [None] * settings.robots
        self.records: list[np.ndarray] = []

    def reproduce(self) -> None:
        s = self.settings
        swarm = self.swarm
        groups = parent_groups(swarm.poses, s.parents)
        genomes = swarm.genomes
        fitness = _fitness_values(swarm.fitness, s.fitness_arithmetic == "int")
        children = []
        sources = []  # the robot whose genome (or topology, under Cross) each child carries
        for group in groups.tolist():
            parents = [genomes[j] for j in group]
            values = [fitness[j] for j in group]
            if s.recombination == "trivial":
                chosen = best_parent(parents, values, self.rng, tie=s.tie, indices=group)
                children.append(parents[chosen])
            else:
                child, chosen = cross_parent(parents, values, self.rng)
                children.append(child)
            sources.append(group[chosen])
        if s.reproduction_fitness == "inherit":
            swarm.fitness[:] = swarm.fitness[sources]
        for i, child in enumerate(children):
            swarm.set_genome(i, child)

    def store(self) -> None:
        """The Memory Genome's store under ``memory_store = "interval"`` (the kernel stores after
        every snapshot otherwise): the same rule, f > 0 and better than what is stored."""
        swarm = self.swarm
        better = (swarm.fitness > 0.0) & (~swarm.has_stored | (swarm.fitness > swarm.stored))
        for i in np.flatnonzero(better).tolist():
            swarm.stored[i] = swarm.fitness[i]
            swarm.has_stored[i] = True
            self.memory[i] = swarm.genomes[i]

    def restore(self) -> None:
        swarm = self.swarm
        stored_value = self.settings.restore_fitness == "stored"
        for i, stored in enumerate(self.memory):
            if stored is not None and swarm.fitness[i] <= 0.0:
                swarm.set_genome(i, stored)
                if stored_value:
                    swarm.fitness[i] = swarm.stored[i]

    def mutate(self) -> None:
        swarm = self.swarm
        rng = self.rng
        fresh = self.settings.fresh_operands
        for i in range(swarm.n):
            child, _, applied = mutate(swarm.genomes[i], rng, fresh_operands=fresh)
            if applied:
                swarm.set_genome(i, child)

    def record(self, t: int) -> None:
        swarm = self.swarm
        rows = np.zeros(swarm.n, dtype=SNAPSHOT_DTYPE)
        rows["cycle"] = t
        rows["robot"] = np.arange(swarm.n)
        rows["fitness"] = swarm.fitness
        rows["stored_fitness"] = np.where(swarm.has_stored, swarm.stored, np.nan)
        rows["states"] = [len(a.states) for a in swarm.genomes]
        rows["transitions"] = [transition_count(a) for a in swarm.genomes]
        rows["reachable"] = [reachable_count(a) for a in swarm.genomes]
        rows["x"] = swarm.poses[:, 0]
        rows["y"] = swarm.poses[:, 1]
        rows["heading"] = swarm.poses[:, 2]
        rows["collisions"] = swarm.collisions
        rows["gate_passes"] = swarm.gate_passes
        rows["moving_cycles"] = swarm.moving
        rows["blocked_cycles"] = swarm.blocked
        self.records.append(rows)

    def run(self) -> RunResult:
        s = self.settings
        swarm = self.swarm
        reproduce = s.parents > 1
        memory = s.memory_genome
        intervals = [s.mutation_interval, s.record_interval]
        if reproduce:
            intervals.append(s.reproduction_interval)
        if memory:
            intervals.append(s.memory_interval)
        t = 1
        while t <= s.cycles:
            # The block ends at the next cycle where some genome event or record falls.
            end = min(min((t + iv - 1) // iv * iv for iv in intervals), s.cycles)
            swarm.run(t, end)
            if memory and swarm.stored_now.any():
                for i in np.flatnonzero(swarm.stored_now).tolist():
                    self.memory[i] = swarm.genomes[i]
                swarm.stored_now[:] = False
            restore = memory and end % s.memory_interval == 0
            if restore and s.memory_store == "interval":
                self.store()
            # With final_events = "skip" the final population is what the last snapshot and
            # evaporation left, not what the last cycle's genome events copied into it.
            events = end < s.cycles or s.final_events == "apply"
            restore = restore and events
            if restore and s.memory_restore == "before_reproduction":
                self.restore()
            if events and reproduce and end % s.reproduction_interval == 0:
                self.reproduce()
            if restore and s.memory_restore == "after_reproduction":
                self.restore()
            if events and end % s.mutation_interval == 0:
                self.mutate()
            if end % s.record_interval == 0:
                self.record(end)
            t = end + 1
        return RunResult(
            settings=s,
            seed=self.seed,
            fitness=swarm.fitness.copy(),
            genomes=tuple(swarm.genomes),
            memory_genomes=tuple(self.memory),
            memory_fitness=np.where(swarm.has_stored, swarm.stored, np.nan),
            collisions=swarm.collisions.copy(),
            gate_passes=swarm.gate_passes.copy(),
            moving_cycles=swarm.moving.copy(),
            blocked_cycles=swarm.blocked.copy(),
            snapshots=(
                np.concatenate(self.records) if self.records else np.zeros(0, SNAPSHOT_DTYPE)
            ),
        )


def run_simulation(
    settings: Settings, seed: int, *, initial_genomes: Sequence[Automaton] | None = None
) -> RunResult:
    """One whole evolutionary run: empty initial genomes, docs/spec.md §8's schedule.

    Args:
        settings: every parameter and reading of the run.
        seed: the run's seed; the result is a pure function of (settings, seed), bit for bit.
        initial_genomes: one automaton per robot to start from instead of the empty ones (for
            experiments beyond the paper's, e.g. seeding a swarm with an evolved behaviour).

    Returns:
        The final population, per-robot counts and the records every ``record_interval`` cycles.
    """
    # The genome objects form no reference cycles, and a run keeps tens of thousands of them
    # alive in its pool of compiled states, over which Python's cycle collector would otherwise
    # walk again and again (a third of the run's time). Reference counting frees everything.
    enabled = gc.isenabled()
    gc.disable()
    try:
        return _Run(settings, seed, initial_genomes).run()
    finally:
        if enabled:
            gc.enable()
