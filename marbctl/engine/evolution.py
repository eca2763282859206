"""One evolutionary run (docs/spec.md §3-§8): the kernel between genome events, events in Python.

The kernel runs each block of cycles up to the next cycle with a genome event or a population
record; snapshots, the Memory Genome's store and evaporation happen inside it (the genome is
constant within a block, so the store only needs to know *that* it happened). After the block
come that cycle's reproduction, Memory Genome restore and mutation (docs/spec.md §8), then the
record. Under the paper's clock every robot's timers share one phase, so a genome event is every
robot's; under ``mating = "encounter"`` each robot's timers have phases of their own and the
kernel ends a block early where robots meet and mate (docs/model.md, "Mating by encounter").
Every random draw comes from one generator seeded with the run's seed, in a fixed order
(placement, the encounter's phases, then per event robot by robot), so a run is a pure function
of settings and seed.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass
from heapq import heappop, heappush
from typing import NamedTuple, cast, get_args

import numpy as np
from numba import njit

from marbctl.engine.arena import _BYTES, _N_STATES, _N_TRANSITIONS, _REACHABLE
from marbctl.engine.kernel import SETTLE_NONE, Counters
from marbctl.engine.result import SNAPSHOT_DTYPE, RunResult
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.engine.trajectory import Trajectory
from marbctl.model.automaton import Automaton
from marbctl.model.recombination import TieRule
from marbctl.world.field import load_field
from marbctl.world.placement import initial_poses

#: The genome arena's rows in use (all kinds together) beyond which a run drops the genomes that
#: nothing holds any more: some 40 MB of rows, several times what an 80,000-cycle run of the
#: paper's costliest cell adds.
COMPACT_ROWS = 1 << 21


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


class Groups(NamedTuple):
    """Parent groups: ``rows[g, :sizes[g]]`` are group g's robots, the receiver first (the rest
    of the row is padding)."""

    rows: np.ndarray
    sizes: np.ndarray


def group_arrays(groups: Sequence[Sequence[int]]) -> Groups:
    """The :class:`Groups` of these groups of robot indices."""
    p = max(map(len, groups))
    rows = np.zeros((len(groups), p), dtype=np.int64)
    for g, group in enumerate(groups):
        rows[g, : len(group)] = group
    return Groups(rows, np.array([len(group) for group in groups], dtype=np.int64))


@njit(cache=True)
def _ties(values: np.ndarray, sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # Per group, the best value, and the number of parents tied for it where the receiver is
    # not among them and more than one is: a tie to break at random (0 elsewhere).
    best = np.empty(len(sizes), dtype=np.float64)
    ties = np.zeros(len(sizes), dtype=np.int64)
    for g in range(len(sizes)):
        best[g] = values[g, 0]
        for d in range(1, sizes[g]):
            best[g] = max(best[g], values[g, d])
        if values[g, 0] == best[g]:
            continue
        count = 0
        for d in range(sizes[g]):
            if values[g, d] == best[g]:
                count += 1
        if count > 1:
            ties[g] = count
    return best, ties


@njit(cache=True)
def _best_parents(
    values: np.ndarray,
    rows: np.ndarray,
    sizes: np.ndarray,
    lowest_index: bool,
    bests: np.ndarray,
    ties: np.ndarray,
    raw: np.ndarray,
) -> np.ndarray:
    # best_parent's choice in each group (see best_parents), tie g broken by raw[g].
    chosen = np.zeros(len(sizes), dtype=np.int64)
    for g in range(len(sizes)):
        best = bests[g]
        if lowest_index:
            for d in range(sizes[g]):
                if values[g, d] == best and (
                    values[g, chosen[g]] != best or rows[g, d] < rows[g, chosen[g]]
                ):
                    chosen[g] = d
            continue
        if values[g, 0] == best:
            continue
        k = raw[g] % np.uint64(ties[g]) if ties[g] > 0 else np.uint64(0)
        seen = np.uint64(0)
        for d in range(sizes[g]):
            if values[g, d] == best:
                if seen == k:
                    chosen[g] = d
                    break
                seen += np.uint64(1)
    return chosen


def best_parents(
    values: np.ndarray,
    groups: Groups,
    tie: str,
    rngs: np.random.Generator | Sequence[np.random.Generator],
) -> np.ndarray:
    """``[best_parent(group, values[g], rngs[g], tie=tie, indices=group) for g ...]`` for every
    parent group at once, drawing the same values in the same order (one 64-bit value for each
    group that breaks a tie at random, in group order).

    Args:
        values: (G, p) float64 each group's fitness values, in its order.
        groups: the groups.
        tie: the tie rule (``model.recombination.TieRule``).
        rngs: one generator for all groups, or one per group.

    Returns:
        (G,) int64 the position of each group's chosen parent.
    """
    if tie not in get_args(TieRule):
        known = " or ".join(repr(rule) for rule in get_args(TieRule))
        raise ValueError(f"unknown tie rule {tie!r} (expected {known})")
    lowest_index = tie == "lowest_index"
    bests, ties = _ties(values, groups.sizes)
    if lowest_index:
        ties[:] = 0  # the lowest index breaks every tie; nothing is drawn
    raw = np.zeros(len(ties), dtype=np.uint64)
    drawing = np.flatnonzero(ties)
    if len(drawing):
        if isinstance(rngs, np.random.Generator):
            raw[drawing] = rngs.bit_generator.random_raw(len(drawing))
        else:
            raw[drawing] = [rngs[g].bit_generator.random_raw() for g in drawing.tolist()]
    return _best_parents(values, groups.rows, groups.sizes, lowest_index, bests, ties, raw)


# reproduction_fitness as _settle reads it: keep the receiver's value, take the source's, or take
# it evaporated to the receiver's phase.
_TAKE = {"keep": 0, "inherit": 1, "inherit_phased": 2}


@njit(cache=True)
def _group_values(fitness: np.ndarray, rows: np.ndarray, integer: bool) -> np.ndarray:
    # Each group's fitness values in its order (truncated under int arithmetic, as int() does).
    values = np.empty(rows.shape, dtype=np.float64)
    for g in range(rows.shape[0]):
        for d in range(rows.shape[1]):
            f = fitness[rows[g, d]]
            values[g, d] = np.trunc(f) if integer else f
    return values


@njit(cache=True)
def _settle(
    fitness: np.ndarray,
    inherited: np.ndarray,
    matings: np.ndarray,
    genome_bytes: np.ndarray,
    genomes: np.ndarray,
    held: np.ndarray,
    rows: np.ndarray,
    sizes: np.ndarray,
    chosen: np.ndarray,
    cross: bool,
    take: int,
    earned: bool,
    integer: bool,
    t: int,
    phases: np.ndarray,
    t_evap: int,
    evaporation: float,
    received: np.ndarray,
) -> None:
    """What a reproduction's matings count and take, before the children are given (the
    genomes ``held`` are the parents'): each receiver's mating and the wire bytes it received
    (``received``, per group: the chosen parent's genome if another's under trivial reproduction,
    every other parent's under Cross), and, unless ``take`` is 0, the fitness value of the parent
    its child's genome (or topology) came from, every value read before any is written; with
    ``take`` 2 evaporated once more where the receiver evaporated since the source last did
    (:func:`evaporated_to_phase`); under ``earned`` a value taken from another robot counts as
    inherited, its positive part."""
    n = len(sizes)
    taken = np.empty(n, dtype=np.float64)
    for g in range(n):
        receiver = rows[g, 0]
        source = rows[g, chosen[g]]
        size = 0
        if cross:
            for d in range(1, sizes[g]):
                size += genomes[held[rows[g, d]], _BYTES]
        elif chosen[g] > 0:
            size = genomes[held[source], _BYTES]
        received[g] = size
        matings[receiver] += 1
        genome_bytes[receiver] += size
        taken[g] = fitness[source]
    if take == 0:
        return
    for g in range(n):
        receiver = rows[g, 0]
        source = rows[g, chosen[g]]
        f = taken[g]
        if take == 2:
            f = evaporated_to_phase(
                f, t, phases[receiver], phases[source], t_evap, evaporation, integer
            )
        fitness[receiver] = f
        if earned and source != receiver:
            # What a robot inherits from another is not its own: the store discounts it (only a
            # positive value is a gift), evaporating in the kernel.
            inherited[receiver] = 0.0 if f < 0.0 else f


@njit(cache=True)
def since_evaporation(t: int, phase: int, t_evap: int) -> int:
    """Cycles from a robot's last evaporation at or before cycle t to t: it evaporates on the
    cycles c with c mod t_evap = phase (the kernel's rule), continued before cycle 1, so that
    its next evaporation is t_evap cycles after the last."""
    return (t - phase) % t_evap


@njit(cache=True)
def evaporated_to_phase(
    value: float,
    t: int,
    receiver_phase: int,
    source_phase: int,
    t_evap: int,
    evaporation: float,
    integer: bool,
) -> float:
    """The fitness value that a receiver inherits from a source after cycle t under
    ``reproduction_fitness = "inherit_phased"``: evaporated once more, as the kernel evaporates
    (truncated under int arithmetic), where the receiver evaporated since its source last did
    (so the receiver's next evaporation comes later than the source's would have), so that the
    value is never worth more than it would have been with its source; the phases are the two
    robots' evaporation phases (docs/model.md, "Evolution without the clock")."""
    if since_evaporation(t, receiver_phase, t_evap) < since_evaporation(t, source_phase, t_evap):
        value = value / evaporation
        if integer:
            value = np.trunc(value)  # as the kernel: -0.0 stays
    return value


class _Timer:
    """A periodic event of each robot: robot i's falls on the cycles t >= 1 with
    t mod interval = phase_i."""

    def __init__(self, interval: int, phases: Sequence[int]) -> None:
        self.interval = interval
        self.by_phase: dict[int, list[int]] = {}
        for robot, phase in enumerate(phases):
            self.by_phase.setdefault(phase, []).append(robot)
        self.phases = sorted(self.by_phase)

    def next_at(self, t: int) -> int:
        """The first cycle >= t at which some robot's event falls."""
        r = t % self.interval
        k = bisect_left(self.phases, r)
        if k < len(self.phases):
            return t - r + self.phases[k]
        return t - r + self.interval + self.phases[0]

    def robots_at(self, t: int) -> list[int]:
        """The robots whose event falls on cycle t, in index order."""
        return self.by_phase.get(t % self.interval, [])

    def between(self, t: int, end: int) -> list[tuple[int, int]]:
        """(cycle, robot) of each event in cycles t..end, end < t + interval, by cycle and
        robot."""
        phases = self.phases
        base = t - t % self.interval
        k = bisect_left(phases, t % self.interval)
        out: list[tuple[int, int]] = []
        while True:
            if k == len(phases):
                k = 0
                base += self.interval
            cycle = base + phases[k]
            if cycle > end:
                return out
            out.extend((cycle, robot) for robot in self.by_phase[phases[k]])
            k += 1


@dataclass(frozen=True)
class Mating:
    """One robot's reproduction: it received a child of its parent group.

    Attributes:
        cycle: the cycle after which it happened.
        robot: the robot that received the child.
        parents: its parent group, the robot itself first.
        source: the parent whose genome (trivial) or topology (Cross) the child carries.
        received: bytes of genome the robot received (marbctl.model.wire).
    """

    cycle: int
    robot: int
    parents: tuple[int, ...]
    source: int
    received: int


@dataclass(frozen=True)
class Watch:
    """A window of a run's own evolution, recorded cycle by cycle (see :func:`watch_run`).

    Attributes:
        first: the window's first cycle; row 0 of ``trajectory.poses`` is the pose before it.
        trajectory: the window: poses, readings and states of every cycle, fitness at its end
            and the counters over it.
        matings: every reproduction in the window, in order.
        result: the whole run, the same as :func:`run_simulation` returns.
    """

    first: int
    trajectory: Trajectory
    matings: tuple[Mating, ...]
    result: RunResult


class _Window:
    """The arrays a watched window fills, and the counters at its start."""

    def __init__(self, first: int, cycles: int, robots: int) -> None:
        self.first = first
        self.last = first + cycles - 1
        self.poses = np.empty((cycles + 1, robots, 3))
        self.sensors = np.empty((cycles, robots, 7), dtype=np.uint8)
        self.states = np.empty((cycles, robots), dtype=np.int32)
        self.trajectory: Trajectory | None = None

    def begin(self, swarm: Swarm) -> None:
        self.poses[0] = swarm.poses
        self.before = Counters._make(c.copy() for c in swarm.counters)

    def end(self, swarm: Swarm) -> None:
        now = swarm.counters
        before = self.before
        self.trajectory = Trajectory(
            poses=self.poses,
            sensors=self.sensors,
            states=self.states,
            fitness=swarm.fitness.copy(),
            collisions=now.collisions - before.collisions,
            gate_passes=now.gate_passes - before.gate_passes,
            moving_cycles=now.moving - before.moving,
            blocked_cycles=now.blocked - before.blocked,
        )


class _Scheduled(NamedTuple):
    """A robot's mutation drawn ahead of its cycle (mating by encounter).

    It took one 64-bit value of the robot's stream (marbctl.model.mutation.mutate), so taking it
    back steps the stream back by one.

    Attributes:
        cycle: the cycle after which it falls.
        base: the id of the genome it mutated; the draw is void if the genome changes before
            then.
        child: the mutated genome's id, None if the mutation changed nothing.
    """

    cycle: int
    base: int
    child: int | None


class _Run:
    """The state of one run between kernel blocks.

    Under the clock every draw comes from one generator. Under encounter each robot draws from a
    stream of its own (its mutations and its matings), spawned from the run's generator; so a
    robot's mutation can be drawn ahead, when its block begins, and switched in by the kernel at
    its cycle (:meth:`Swarm.schedule`), with the very draws the robot would make at that cycle:
    a draw made void by an earlier change of the robot's genome is taken back (its stream
    stepped back) and made again then. The kernel also settles a trivial mating that keeps
    the robot's genome (kernel.run_cycles). ``ahead = False`` ends a block at every mutation
    and every mating instead, the plain reading that the tests compare the scheduled one with.
    ``log`` keeps every mating in :attr:`log`, so no mating is settled in the kernel.
    """

    def __init__(
        self,
        settings: Settings,
        seed: int,
        genomes: Sequence[Automaton] | None,
        ahead: bool = True,
        log: bool = False,
    ) -> None:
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
        self.ahead = ahead and settings.mating == "encounter"
        self.log: list[Mating] | None = [] if log else None
        if log or not self.ahead:
            self.swarm.cfg = self.swarm.cfg._replace(settle=SETTLE_NONE)
        n = settings.robots
        # The id of each robot's Memory Genome in the swarm's arena, -1 for none.
        self.memory = np.full(n, -1, dtype=np.int64)
        self.records: list[np.ndarray] = []
        self.matings = self.swarm.matings
        self.genome_bytes = np.zeros(n, dtype=np.int64)
        self.encounter = settings.mating == "encounter"
        if self.encounter:
            # Each robot's own phase of every timer, drawn in this order.
            swarm = self.swarm
            swarm.snap_offset[:] = self.rng.integers(settings.t_snap, size=n)
            swarm.evap_offset[:] = self.rng.integers(settings.t_evap, size=n)
            mutation = self.rng.integers(settings.mutation_interval, size=n).tolist()
            memory = self.rng.integers(settings.memory_interval, size=n).tolist()
            swarm.memory_offset[:] = memory
            swarm.next_mate[:] = 1 + self.rng.integers(settings.mating_interval, size=n)
            reproduction = [0] * n
            self.streams = self.rng.spawn(n)
            # Their bit generators (default_rng's PCG64), to step a stream back (take_back).
            self.stream_bits = [cast(np.random.PCG64, g.bit_generator) for g in self.streams]
        else:
            mutation = memory = reproduction = [0] * n
        self.scheduled: dict[int, _Scheduled] = {}
        # (cycle, robot) of every draw ahead, earliest first; entries whose draw was taken back
        # or done stay until their cycle has passed, and are then dropped.
        self.due: list[tuple[int, int]] = []
        self.evap_phases = self.swarm.evap_offset.copy()
        self.mutation_phases = mutation
        self.drawn_to = 0  # the mutations of cycles 1..drawn_to are drawn
        self.redraw: set[int] = set()  # robots whose draw was taken back, drawn again when due
        # The arena's rows in use at which the genomes nothing holds are dropped (compact).
        self.compact_at = COMPACT_ROWS
        self.mutation = _Timer(settings.mutation_interval, mutation)
        self.restoring = _Timer(settings.memory_interval, memory)
        self.reproduction = _Timer(settings.reproduction_interval, reproduction)

    def reproduce(self, groups: Groups) -> None:
        """Each group's first robot receives a child of the group (docs/spec.md §6), all from
        the genomes and fitness values as they were before any of them; and counts the mating
        and the bytes of genome it received (docs/model.md, "Mating by encounter")."""
        s = self.settings
        swarm = self.swarm
        held = swarm.held
        rows, sizes = groups
        values = _group_values(swarm.fitness, rows, s.fitness_arithmetic == "int")
        receivers = rows[:, 0]
        rngs: np.random.Generator | list[np.random.Generator] = (
            [self.streams[r] for r in receivers.tolist()] if self.encounter else self.rng
        )
        cross = s.recombination == "cross"
        if cross:
            children, chosen = swarm.arena.cross(held, rows, sizes, values, rngs)
        else:
            chosen = best_parents(values, groups, s.tie, rngs)
            children = held[rows[np.arange(len(sizes)), chosen]]
        received = np.empty(len(sizes), dtype=np.int64)
        _settle(
            swarm.fitness,
            swarm.inherited,
            self.matings,
            self.genome_bytes,
            swarm.arena.arrays.genomes,
            held,
            rows,
            sizes,
            chosen,
            cross,
            _TAKE[s.reproduction_fitness],
            s.memory_genome and s.memory_value == "earned",
            s.fitness_arithmetic == "int",
            self.t,
            self.evap_phases,
            s.t_evap,
            s.evaporation,
            received,
        )
        if self.log is not None:
            sources = rows[np.arange(len(sizes)), chosen].tolist()
            for g, (group, size) in enumerate(zip(rows.tolist(), sizes.tolist(), strict=True)):
                self.log.append(
                    Mating(self.t, group[0], tuple(group[:size]), sources[g], int(received[g]))
                )
        swarm.assign(receivers, children)

    def store(self, robots: Sequence[int]) -> None:
        """The Memory Genome's store under ``memory_store = "interval"`` (the kernel stores after
        every snapshot otherwise): the same rule, f > 0 and better than what is stored."""
        swarm = self.swarm
        earned = self.settings.memory_value == "earned"
        for i in robots:
            f = swarm.fitness[i] - swarm.inherited[i] if earned else swarm.fitness[i]
            if f > 0.0 and (not swarm.has_stored[i] or f > swarm.stored[i]):
                swarm.stored[i] = f
                swarm.has_stored[i] = True
                self.memory[i] = swarm.held[i]

    def restore(self, robots: Sequence[int]) -> None:
        swarm = self.swarm
        stored_value = self.settings.restore_fitness == "stored"
        restored = [i for i in robots if self.memory[i] >= 0 and swarm.fitness[i] <= 0.0]
        if not restored:
            return
        swarm.assign(np.array(restored, dtype=np.int64), self.memory[restored])
        if stored_value:
            swarm.fitness[restored] = swarm.stored[restored]
            swarm.inherited[restored] = 0.0

    def mutate(self, robots: Sequence[int]) -> None:
        swarm = self.swarm
        fresh = self.settings.fresh_operands
        if not self.encounter:
            # Under the clock: every robot's value from the run's generator, in robot order.
            if robots:
                xs = self.rng.bit_generator.random_raw(len(robots))
                chosen = np.array(robots, dtype=np.int64)
                swarm.assign(chosen, swarm.arena.mutants(swarm.held[chosen], xs, fresh))
            return
        drawn = self.scheduled
        for i in robots:
            if i in drawn:
                ahead = drawn.pop(i)
                swarm.cancel(i)
                if ahead.child is not None:
                    swarm.assign(np.array([i]), np.array([ahead.child]))
                continue
            self.redraw.discard(i)
            x = self.streams[i].bit_generator.random_raw(1)
            child = swarm.arena.mutants(swarm.held[i : i + 1], x, fresh)
            swarm.assign(np.array([i]), child)

    def draw_ahead(self, t: int, end: int) -> None:
        """Draw the mutations that fall in cycles t..end of robots that have none drawn, and
        schedule the changes for the kernel."""
        swarm = self.swarm
        fresh = self.settings.fresh_operands
        interval = self.settings.mutation_interval
        # The cycles up to drawn_to are drawn already, but for the draws taken back.
        due = [(t + (self.mutation_phases[i] - t) % interval, i) for i in self.redraw]
        due = [(cycle, i) for cycle, i in due if cycle <= end]
        if end > self.drawn_to:
            due += self.mutation.between(max(t, self.drawn_to + 1), end)
            self.drawn_to = end
        if not due:
            return
        # Each robot's value from its own stream, the mutants all in one call (a robot's draws
        # come from its stream in order whatever the other robots draw).
        robots = [i for _, i in due]
        xs = np.array([self.streams[i].bit_generator.random_raw() for i in robots], np.uint64)
        bases = swarm.held[robots]
        children = swarm.arena.mutants(bases, xs, fresh).tolist()
        for (cycle, i), base, child in zip(due, bases.tolist(), children, strict=True):
            self.redraw.discard(i)
            applied = child != base
            self.scheduled[i] = _Scheduled(cycle, base, child if applied else None)
            heappush(self.due, (cycle, i))
            if applied:
                swarm.schedule(i, child, cycle)

    def compact(self) -> None:
        """Drop the genomes that nothing holds any more (the robots', their Memory Genomes and
        the mutations drawn ahead keep theirs), so that a long run's arena stays bounded."""
        swarm = self.swarm
        drawn = [g for ahead in self.scheduled.values() for g in (ahead.base, ahead.child)]
        holders = np.array([*self.memory.tolist(), *(g for g in drawn if g is not None)])
        renumbered = swarm.compact(holders.astype(np.int64))
        kept = self.memory >= 0
        self.memory[kept] = renumbered[self.memory[kept]]
        self.scheduled = {
            i: ahead._replace(
                base=int(renumbered[ahead.base]),
                child=None if ahead.child is None else int(renumbered[ahead.child]),
            )
            for i, ahead in self.scheduled.items()
        }
        # Compact again only when the arena has doubled what it keeps now.
        self.compact_at = max(self.compact_at, 2 * swarm.arena.rows)

    def take_back(self, robots: Sequence[int]) -> None:
        """Void the mutations drawn ahead for these robots: their streams go back."""
        for i in robots:
            ahead = self.scheduled.pop(i, None)
            if ahead is not None:
                self.stream_bits[i].advance(-1)  # the draw's one 64-bit value
                self.swarm.cancel(i)
                self.redraw.add(i)

    def after_block(self, end: int) -> None:
        """What a block that ran to cycle ``end`` did to the mutations drawn ahead: those before
        ``end`` happened (the kernel switched them in); stores name the genome they stored."""
        swarm = self.swarm
        scheduled = self.scheduled
        due = self.due
        done: dict[int, _Scheduled] = {}
        while due and due[0][0] < end:
            cycle, i = heappop(due)
            ahead = scheduled.get(i)
            if ahead is not None and ahead.cycle == cycle:
                done[i] = scheduled.pop(i)
        if self.settings.memory_genome and np.count_nonzero(swarm.stored_now):
            for i in np.flatnonzero(swarm.stored_now).tolist():
                ahead = done.get(i)
                if swarm.stored_now[i] == 1 and ahead is not None:
                    self.memory[i] = ahead.base  # stored before the kernel switched it
                else:
                    self.memory[i] = swarm.held[i]
            swarm.stored_now[:] = 0

    def mating_groups(self, t: int) -> Groups | None:
        """The parent groups of the robots that reproduce after cycle t, None for none."""
        s = self.settings
        swarm = self.swarm
        if s.parents == 1:
            return None
        if self.encounter:
            count = int(swarm.n_mates[0])
            if count == 0:
                return None
            swarm.n_mates[0] = 0
            sizes = 1 + swarm.n_partners[:count]
            rows = np.zeros((count, int(sizes.max())), dtype=np.int64)
            rows[:, 0] = swarm.mates[:count]
            rows[:, 1:] = swarm.partners[:count, : rows.shape[1] - 1]
            return Groups(rows, sizes)
        if not self.reproduction.robots_at(t):
            return None
        rows = parent_groups(swarm.poses, s.parents)
        return Groups(rows, np.full(len(rows), rows.shape[1], dtype=np.int64))

    def record(self, t: int) -> None:
        swarm = self.swarm
        rows = np.zeros(swarm.n, dtype=SNAPSHOT_DTYPE)
        rows["cycle"] = t
        rows["robot"] = np.arange(swarm.n)
        rows["fitness"] = swarm.fitness
        rows["stored_fitness"] = np.where(swarm.has_stored, swarm.stored, np.nan)
        genomes = swarm.arena.arrays.genomes[swarm.held]
        rows["states"] = genomes[:, _N_STATES]
        rows["transitions"] = genomes[:, _N_TRANSITIONS]
        rows["reachable"] = genomes[:, _REACHABLE]
        rows["x"] = swarm.poses[:, 0]
        rows["y"] = swarm.poses[:, 1]
        rows["heading"] = swarm.poses[:, 2]
        rows["collisions"] = swarm.collisions
        rows["gate_passes"] = swarm.gate_passes
        rows["moving_cycles"] = swarm.moving
        rows["blocked_cycles"] = swarm.blocked
        rows["matings"] = self.matings
        rows["genome_bytes"] = self.genome_bytes
        self.records.append(rows)

    def run(self, window: _Window | None = None) -> RunResult:
        """The whole run; with a window, its cycles are recorded (see :func:`watch_run`)."""
        s = self.settings
        swarm = self.swarm
        memory = s.memory_genome
        record = s.record_interval
        # Drawn ahead, a robot's mutation needs no block of its own; a block then spans at most
        # one mutation of each robot.
        timers = [] if self.ahead else [self.mutation]
        if s.parents > 1 and not self.encounter:
            timers.append(self.reproduction)
        if memory and not (self.ahead and swarm.cfg.restore_check):
            # (Otherwise the kernel ends a block where a restore changes a genome.)
            timers.append(self.restoring)
        span = s.mutation_interval - 1 if self.ahead else s.cycles
        first, last = (window.first, window.last) if window is not None else (0, -1)
        t = 1
        while t <= s.cycles:
            if swarm.arena.rows > self.compact_at:
                self.compact()
            # The block ends at the next cycle where some genome event or record falls, or
            # (under encounter) where robots meet and mate; a recorded window has blocks of its
            # own.
            end = min(
                min((timer.next_at(t) for timer in timers), default=s.cycles),
                (t + record - 1) // record * record,
                t + span,
                s.cycles,
            )
            if t < first <= end:
                end = first - 1
            elif t <= last < end:
                end = last
            if self.ahead:
                self.draw_ahead(t, end)
            if window is not None and first <= t <= last:
                if t == first:
                    window.begin(swarm)
                row = t - first
                end = swarm.run(
                    t, end, window.poses[row:], window.sensors[row:], window.states[row:]
                )
            else:
                end = swarm.run(t, end)
            self.t = end
            if self.ahead:
                self.after_block(end)
            elif memory and np.count_nonzero(swarm.stored_now):
                stored = np.flatnonzero(swarm.stored_now)
                self.memory[stored] = swarm.held[stored]
                swarm.stored_now[:] = 0
            restoring = self.restoring.robots_at(end) if memory else []
            if restoring and s.memory_store == "interval":
                self.store(restoring)
            groups = self.mating_groups(end)
            # With final_events = "skip" the final population is what the last snapshot and
            # evaporation left, not what the last cycle's genome events copied into it.
            if end < s.cycles or s.final_events == "apply":
                if s.memory_restore == "before_reproduction":
                    self.restore(restoring)
                if groups is not None:
                    # A mating robot draws from its stream before its next mutation does.
                    self.take_back(groups.rows[:, 0].tolist())
                    self.reproduce(groups)
                if s.memory_restore == "after_reproduction":
                    self.restore(restoring)
                if restoring and self.scheduled:
                    # A restore that changed a genome voids the mutation drawn from the old one.
                    drawn = self.scheduled
                    changed = [i for i in restoring if i in drawn]
                    self.take_back([i for i in changed if swarm.held[i] != drawn[i].base])
                self.mutate(self.mutation.robots_at(end))
            if end % record == 0:
                self.record(end)
            if window is not None and end == last:
                window.end(swarm)
            t = end + 1
        return RunResult(
            settings=s,
            seed=self.seed,
            fitness=swarm.fitness.copy(),
            genomes=tuple(swarm.genomes),
            memory_genomes=tuple(
                swarm.automaton(g) if g >= 0 else None for g in self.memory.tolist()
            ),
            memory_fitness=np.where(swarm.has_stored, swarm.stored, np.nan),
            collisions=swarm.collisions.copy(),
            gate_passes=swarm.gate_passes.copy(),
            moving_cycles=swarm.moving.copy(),
            blocked_cycles=swarm.blocked.copy(),
            matings=self.matings.copy(),
            genome_bytes=self.genome_bytes.copy(),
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
    return _Run(settings, seed, initial_genomes).run()


def watch_run(settings: Settings, seed: int, first: int, cycles: int) -> Watch:
    """Run a whole run and record a window of its own evolution cycle by cycle.

    The run is the one :func:`run_simulation` makes of the same settings and seed (recording
    changes nothing in it), so a stored run can be watched again exactly.

    Args:
        settings, seed: the run.
        first: the window's first cycle, 1..settings.cycles.
        cycles: the window's length; it ends at the run's last cycle at the latest.

    Returns:
        The window's trajectory and matings, and the whole run's result.

    Raises:
        ValueError: ``first`` outside the run or ``cycles`` < 1.
    """
    if not 1 <= first <= settings.cycles:
        raise ValueError(f"first: expected a cycle in 1..{settings.cycles}, got {first}")
    if cycles < 1:
        raise ValueError(f"cycles: expected a count >= 1, got {cycles}")
    window = _Window(first, min(cycles, settings.cycles - first + 1), settings.robots)
    run = _Run(settings, seed, None, log=True)
    result = run.run(window)
    assert window.trajectory is not None and run.log is not None
    matings = tuple(m for m in run.log if window.first <= m.cycle <= window.last)
    return Watch(window.first, window.trajectory, matings, result)
