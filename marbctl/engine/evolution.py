"""One evolutionary run (docs/spec.md §3-§8): the kernel, each cycle's genome events in it.

The kernel (:mod:`marbctl.engine.kernel`) runs the cycles, and ends each cycle in which a robot
has a genome event with the cycle's events (:mod:`marbctl.engine.events`): snapshots, the Memory
Genome's store and evaporation inside every cycle, then, where they fall, reproduction, the
Memory Genome's restore and mutation (docs/spec.md §8). Under the paper's clock every robot's
timers share one phase, so a genome event is every robot's; under ``mating = "encounter"`` each
robot's timers have phases of their own and robots mate where they meet (docs/model.md, "Mating
by encounter"). This module drives the kernel from one population record to the next, and
between them only where the kernel asks: for room in the genome arena, or for draws.

Every random draw comes from one generator seeded with the run's seed, in a fixed order:
placement, the encounter's phases, then the genome events' values, read under the clock from the
run's generator in robot and group order, under encounter from a stream of each robot's own,
spawned from the run's generator (:class:`marbctl.engine.events.Events` buffers them). So a run
is a pure function of settings and seed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from marbctl.engine.arena import _N_STATES, _N_TRANSITIONS, _REACHABLE, grown
from marbctl.engine.events import (
    LOG_CYCLE,
    LOG_PARENTS,
    LOG_RECEIVED,
    LOG_ROBOT,
    LOG_SIZE,
    LOG_SOURCE,
    NEEDED,
    PENDING,
    STREAM,
)
from marbctl.engine.kernel import Counters
from marbctl.engine.result import SNAPSHOT_DTYPE, RunResult
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.engine.trajectory import Trajectory
from marbctl.model.automaton import Automaton
from marbctl.world.field import load_field
from marbctl.world.placement import initial_poses

#: The genome arena's rows in use (all kinds together) beyond which a run drops the genomes that
#: nothing holds any more: some 40 MB of rows, several times what an 80,000-cycle run of the
#: paper's costliest cell adds.
COMPACT_ROWS = 1 << 21

#: Raw values buffered per stream (Events.raw): the run's one stream under the clock, each
#: robot's under encounter. A buffer is refilled when an event finds too few values in it.
CLOCK_DRAWS = 1 << 15
OWN_DRAWS = 1 << 11

#: Matings the log holds per robot before the kernel returns for it to be read (Config.log).
LOG_MATINGS = 64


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


class _Run:
    """The state of one run between kernel calls.

    ``log`` keeps every mating in :attr:`log` (the kernel writes them into Events.log, read here
    after every call). ``defer`` makes the kernel stop before every cycle's genome events and
    leaves them to this class, which calls the same compiled events (:meth:`Swarm.cycle_events`):
    the same run, which the tests compare with the kernel's and the benchmarks time the events
    by.
    """

    def __init__(
        self,
        settings: Settings,
        seed: int,
        genomes: Sequence[Automaton] | None,
        log: bool = False,
        defer: bool = False,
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
        self.swarm = swarm = Swarm(field, poses, settings, genomes)
        self.log: list[Mating] | None = [] if log else None
        n = settings.robots
        events = swarm.events
        if settings.mating == "encounter":
            # Each robot's own phase of every timer, drawn in this order.
            swarm.snap_offset[:] = self.rng.integers(settings.t_snap, size=n)
            swarm.evap_offset[:] = self.rng.integers(settings.t_evap, size=n)
            events.mutation_offset[:] = self.rng.integers(settings.mutation_interval, size=n)
            swarm.memory_offset[:] = self.rng.integers(settings.memory_interval, size=n)
            swarm.next_mate[:] = 1 + self.rng.integers(settings.mating_interval, size=n)
            self.streams = self.rng.spawn(n)
            draws = OWN_DRAWS
        else:
            self.streams = [self.rng]
            draws = CLOCK_DRAWS
        raw = np.empty((len(self.streams), draws), dtype=np.uint64)
        for s, stream in enumerate(self.streams):
            raw[s] = stream.bit_generator.random_raw(draws)
        p = events.rows.shape[1]
        swarm.events = events._replace(
            raw=raw,
            cursor=np.zeros(len(self.streams), dtype=np.int64),
            log=np.zeros((LOG_MATINGS * n if log else 0, LOG_PARENTS + p), dtype=np.int64),
        )
        swarm.cfg = swarm.cfg._replace(evolve=True, log=log, defer=defer)
        self.memory = swarm.events.memory
        self.matings = swarm.matings
        self.genome_bytes = swarm.events.genome_bytes
        # One row per robot and record (every record_interval cycles), filled as they come.
        records = settings.cycles // settings.record_interval
        self.snapshots = np.zeros(records * n, dtype=SNAPSHOT_DTYPE)
        self.snapshots["robot"] = np.tile(np.arange(n), records)
        self.recorded = 0
        # The arena's rows in use at which the genomes nothing holds are dropped (compact).
        self.compact_at = COMPACT_ROWS

    def provide(self) -> None:
        """What the events that stopped lack (Events.progress): room in the arena, or values in
        a stream's buffer (refilled, the unread values kept first; enlarged if too small)."""
        swarm = self.swarm
        progress = swarm.events.progress
        s = int(progress[STREAM])
        if s == -1:
            swarm.arena.arrays = grown(swarm.arena.arrays)
        elif s >= 0:
            events = swarm.events
            size = max(events.raw.shape[1], int(progress[NEEDED]))
            if size == events.raw.shape[1]:
                self.refill(s, events.raw)
                return
            # A wider buffer for every stream, each refilled into it.
            raw = np.empty((len(events.raw), size), dtype=np.uint64)
            for stream in range(len(raw)):
                self.refill(stream, raw)
            swarm.events = events._replace(raw=raw)

    def refill(self, s: int, into: np.ndarray) -> None:
        """Stream s's unread values first in row s of ``into``, then new ones from the stream,
        the row read from its start."""
        events = self.swarm.events
        unread = events.raw[s, events.cursor[s] :].copy()
        into[s, : len(unread)] = unread
        into[s, len(unread) :] = self.streams[s].bit_generator.random_raw(
            into.shape[1] - len(unread)
        )
        events.cursor[s] = 0

    def finish(self, t: int) -> None:
        """Cycle t's genome events, from where the kernel left them: with what they lacked
        provided, the kernel goes on with them alone (a block of no cycles), or under ``defer``
        the compiled events called from here."""
        swarm = self.swarm
        while swarm.events.progress[PENDING] == t:
            self.provide()
            if swarm.cfg.defer:
                swarm.cycle_events(t)
            else:
                swarm.run(t + 1, t)

    def read_log(self) -> None:
        """Move the matings the kernel logged into :attr:`log`."""
        events = self.swarm.events
        count = int(events.n_log[0])
        if self.log is None or count == 0:
            return
        for row in events.log[:count].tolist():
            size = row[LOG_SIZE]
            self.log.append(
                Mating(
                    row[LOG_CYCLE],
                    row[LOG_ROBOT],
                    tuple(row[LOG_PARENTS : LOG_PARENTS + size]),
                    row[LOG_SOURCE],
                    row[LOG_RECEIVED],
                )
            )
        events.n_log[0] = 0

    def compact(self) -> None:
        """Drop the genomes that nothing holds any more (the robots' and their Memory Genomes
        keep theirs), so that a long run's arena stays bounded."""
        self.swarm.compact(np.zeros(0, dtype=np.int64))
        # Compact again only when the arena has doubled what it keeps now.
        self.compact_at = max(self.compact_at, 2 * self.swarm.arena.rows)

    def record(self, t: int) -> None:
        swarm = self.swarm
        rows = self.snapshots[self.recorded : self.recorded + swarm.n]
        self.recorded += swarm.n
        rows["cycle"] = t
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

    def run(self, window: _Window | None = None) -> RunResult:
        """The whole run; with a window, its cycles are recorded (see :func:`watch_run`)."""
        s = self.settings
        swarm = self.swarm
        record = s.record_interval
        first, last = (window.first, window.last) if window is not None else (0, -1)
        t = 1
        while t <= s.cycles:
            if swarm.arena.rows > self.compact_at:
                self.compact()
            # A block runs to the next record, or the run's end; a recorded window has blocks
            # of its own.
            end = min((t + record - 1) // record * record, s.cycles)
            if t < first <= end:
                end = first - 1
            elif t <= last < end:
                end = last
            if window is not None and first <= t <= last:
                if t == first:
                    window.begin(swarm)
                row = t - first
                reached = swarm.run(
                    t, end, window.poses[row:], window.sensors[row:], window.states[row:]
                )
            else:
                reached = swarm.run(t, end)
            self.finish(reached)
            self.read_log()
            if reached == end:
                if end % record == 0:
                    self.record(end)
                if window is not None and end == last:
                    window.end(swarm)
            t = reached + 1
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
            snapshots=self.snapshots,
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
