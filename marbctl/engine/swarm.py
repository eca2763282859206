"""The swarm's state between kernel calls: per-robot arrays, genomes and their compiled slots.

Both a whole run (:mod:`marbctl.engine.evolution`) and a replay (:mod:`marbctl.engine.replay`)
drive the kernel through this class; it owns the rule of a genome change (docs/model.md: the
robot keeps its state if the id still exists, else it goes to q0 as a change of state).
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Sequence

import numpy as np

from marbctl.engine import kernel as k
from marbctl.engine.compile import Pool
from marbctl.engine.settings import Settings
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.world.field import Field
from marbctl.world.sensors import sensor_tables


class Swarm:
    """All robots of one world: poses, control state, fitness, counters and genomes.

    Attributes:
        poses: (robots, 3) float64 x mm, y mm, heading degrees.
        genomes: each robot's current automaton.
        state: (robots,) int32 current state id, 0 for none; fresh: (robots,) bool, the next
            step counts as a change of state; act_kind, act_left: (robots,) the running action.
        pool, rmap, initial: the compiled states, each robot's id -> pool index row (robots, 256)
            and its q0's id (0 for an empty automaton).
        fitness: (robots,) float64.
        stored, has_stored, stored_now: (robots,) the Memory Genome's fitness and flags.
        inherited: (robots,) under memory_value = "earned", the inherited part of the fitness
            (see kernel.Robots).
        collisions, gate_passes, moving, blocked, matings: (robots,) int64 cumulative counters
            (blocked: cycles with a blocked step, whatever the collision_count rule; matings:
            reproductions received, see kernel.Counters).
        snap_offset, evap_offset: (robots,) int64 each robot's snapshot and evaporation phase.
        next_mate, mates, n_mates, partners, n_partners: under mating = "encounter", the first
            cycle each robot may mate, and the robots the last block ended for with their
            partners (see kernel.Robots).
        cfg, world, robots, sensing, counters: the kernel's groups (marbctl.engine.kernel);
            robots and counters hold the very arrays above, so they are updated in place, never
            rebound.
    """

    def __init__(
        self,
        field: Field,
        poses: np.ndarray,
        settings: Settings,
        genomes: Sequence[Automaton] | None = None,
    ) -> None:
        self.field = field
        self.settings = settings
        n = poses.shape[0]
        self.n = n
        self.poses = np.array(poses, dtype=np.float64).reshape(n, 3)
        k.check_sensor_model()
        self.cfg = k.kernel_config(settings, field)
        gate = field.gate
        edges, rays = sensor_tables(settings)
        self.world = k.World(
            segments=np.ascontiguousarray(field.segments, dtype=np.float64),
            gate=np.array(
                [gate.x, gate.y_low, gate.y_high] if gate is not None else [0.0, 0.0, 0.0]
            ),
            edges=edges,
            rays=rays,
        )
        self.pool = Pool(cross=settings.recombination == "cross")
        # q0's id (0: empty); the map from state ids to pool entries, rmap, is set below.
        self.initial = np.zeros(n, dtype=np.int32)
        self._dirty: set[int] = set()
        self._program: k.Program | None = None
        self._run_cycles: Callable[..., int] | None = None  # see run
        self.state = np.zeros(n, dtype=np.int32)
        self.fresh = np.ones(n, dtype=np.bool_)
        self.act_kind = np.zeros(n, dtype=np.int64)
        self.act_left = np.zeros(n, dtype=np.int64)
        self.fitness = np.zeros(n)
        self.stored = np.zeros(n)
        self.has_stored = np.zeros(n, dtype=np.bool_)
        self.inherited = np.zeros(n)
        self.stored_now = np.zeros(n, dtype=np.int8)
        self.coll_snap = np.zeros(n, dtype=np.int64)
        self.gate_snap = np.zeros(n, dtype=np.bool_)
        self.blocked_prev = np.zeros(n, dtype=np.bool_)
        self.collisions = np.zeros(n, dtype=np.int64)
        self.gate_passes = np.zeros(n, dtype=np.int64)
        self.moving = np.zeros(n, dtype=np.int64)
        self.blocked = np.zeros(n, dtype=np.int64)
        self.matings = np.zeros(n, dtype=np.int64)
        self.snap_offset = np.array(settings.snapshot_offsets(n), dtype=np.int64)
        self.evap_offset = np.zeros(n, dtype=np.int64)
        self.memory_offset = np.zeros(n, dtype=np.int64)
        self.next_mate = np.zeros(n, dtype=np.int64)
        self.mates = np.zeros(n, dtype=np.int64)
        self.n_mates = np.zeros(1, dtype=np.int64)
        self.partners = np.zeros((n, max(n - 1, 1)), dtype=np.int64)
        self.n_partners = np.zeros(n, dtype=np.int64)
        self.switch_at = np.zeros(n, dtype=np.int64)
        self.switched = np.zeros(n, dtype=np.int64)
        self.n_switched = np.zeros(1, dtype=np.int64)
        # Scheduled genomes (see schedule): each robot's map row and q0, and the automata. The
        # map rows of the genomes and of the scheduled ones are one array, written in one call.
        self._maps = np.full((2 * n, 256), -1, dtype=np.int32)
        self.rmap = self._maps[:n]
        self.next_rmap = self._maps[n:]
        self.next_initial = np.zeros(n, dtype=np.int32)
        self.scheduled: dict[int, Automaton] = {}
        self._scheduled_dirty: set[int] = set()
        self.genomes: list[Automaton] = [EMPTY] * n
        # The kernel's view of the arrays above: the same objects, grouped.
        self.robots = k.Robots(
            poses=self.poses,
            state=self.state,
            fresh=self.fresh,
            act_kind=self.act_kind,
            act_left=self.act_left,
            fitness=self.fitness,
            stored=self.stored,
            has_stored=self.has_stored,
            inherited=self.inherited,
            stored_now=self.stored_now,
            coll_snap=self.coll_snap,
            gate_snap=self.gate_snap,
            blocked_prev=self.blocked_prev,
            snap_offset=self.snap_offset,
            evap_offset=self.evap_offset,
            memory_offset=self.memory_offset,
            next_mate=self.next_mate,
            mates=self.mates,
            n_mates=self.n_mates,
            partners=self.partners,
            n_partners=self.n_partners,
            switch_at=self.switch_at,
            switched=self.switched,
            n_switched=self.n_switched,
        )
        self.sensing = k.new_sensing(n)
        self.counters = k.Counters(
            collisions=self.collisions,
            gate_passes=self.gate_passes,
            moving=self.moving,
            blocked=self.blocked,
            matings=self.matings,
        )
        # Placeholders of the recording arrays' types, so one compiled kernel serves both uses.
        self._no_recording = k.Recording(
            poses=np.zeros((0, 0, 0)),
            sensors=np.zeros((0, 0, 0), dtype=np.uint8),
            states=np.zeros((0, 0), dtype=np.int32),
        )
        if genomes is not None:
            if len(genomes) != n:
                raise ValueError(f"expected {n} automata, one per pose, got {len(genomes)}")
            for i, a in enumerate(genomes):
                self.set_genome(i, a)

    def set_genome(self, robot: int, a: Automaton) -> None:
        """Give a robot a new genome; the same object is no change at all.

        The robot keeps its state if that id exists in ``a`` (its running action goes on);
        otherwise its state becomes q0 of ``a`` and the next step counts as a change of state. An
        empty automaton leaves the robot with no state and no running action.
        """
        if a is self.genomes[robot]:
            return
        self.genomes[robot] = a
        self.sensing.settled[robot] = False
        # Compiling waits for the next kernel call: a genome replaced again in the same cycle
        # (reproduction, then restore, then mutation) is never compiled.
        self._dirty.add(robot)
        initial = a.initial
        if initial is None:
            self.initial[robot] = 0
            self.state[robot] = 0
            self.fresh[robot] = True
            self.act_kind[robot] = k.ACT_NONE
            self.act_left[robot] = 0
            return
        self.initial[robot] = initial
        if int(self.state[robot]) not in a:
            self.state[robot] = initial
            self.fresh[robot] = True

    def schedule(self, robot: int, a: Automaton, cycle: int) -> None:
        """Give a robot genome ``a`` after cycle ``cycle`` of the next kernel call, if that call
        runs past it; otherwise it stays scheduled (see :meth:`cancel`).

        The change follows :meth:`set_genome`'s rule, inside the kernel, so that a robot's own
        mutation on its own phase needs no return to Python. ``a`` must differ from the current
        genome.
        """
        self.scheduled[robot] = a
        self._scheduled_dirty.add(robot)
        self.switch_at[robot] = cycle

    def cancel(self, robot: int) -> None:
        """Drop a robot's scheduled genome (no-op if it has none)."""
        if self.scheduled.pop(robot, None) is not None:
            self._scheduled_dirty.discard(robot)
            self.switch_at[robot] = 0

    def _load_maps(self) -> None:
        # The robots whose genome (or scheduled genome) changed get their id -> pool index rows
        # rewritten, all in one compiled call rather than a few numpy operations per change.
        rows = sorted(self._dirty)
        genomes = [self.genomes[r] for r in rows]
        self._dirty.clear()
        if self._scheduled_dirty:
            scheduled = sorted(self._scheduled_dirty)
            self._scheduled_dirty.clear()
            for r in scheduled:
                a = self.scheduled[r]
                rows.append(self.n + r)
                genomes.append(a)
                self.next_initial[r] = a.initial or 0
        packed = array("q")
        automaton = self.pool.automaton
        for a in genomes:
            packed.extend(automaton(a).packed)
        k.load_maps(self._maps, array("q", rows), packed)

    def run(
        self,
        t_start: int,
        t_end: int,
        rec_poses: np.ndarray | None = None,
        rec_sensors: np.ndarray | None = None,
        rec_states: np.ndarray | None = None,
    ) -> int:
        """Advance cycles ``t_start .. t_end`` with the current genomes (see kernel.run_cycles).

        Returns:
            The last cycle run: ``t_end``, or under mating = "encounter" the first cycle at
            which a robot mates (``mates`` marks them).
        """
        pool = self.pool
        if self._dirty or self._scheduled_dirty:
            self._load_maps()  # compiles the new genomes' states, so before the flush
            pool.flush()
        recording = self._no_recording
        if rec_poses is not None and rec_sensors is not None and rec_states is not None:
            recording = k.Recording(poses=rec_poses, sensors=rec_sensors, states=rec_states)
        record = recording is not self._no_recording
        program = self._program
        if (
            program is None
            or program.states is not pool.states
            or program.transitions is not pool.transitions
            or program.code is not pool.code
        ):
            program = k.Program(
                pool.states,
                pool.transitions,
                pool.code,
                self.rmap,
                self.initial,
                self.next_rmap,
                self.next_initial,
            )
            self._program = program
        args = (
            t_start,
            t_end,
            self.cfg,
            self.world,
            program,
            self.robots,
            self.sensing,
            self.counters,
            record,
            recording,
        )
        if record:
            # A recorded window's arrays come from the caller: the dispatcher checks their types.
            reached: int = k.run_cycles(*args)
        else:
            if self._run_cycles is None:
                # Typed once: the groups keep their arrays, so every later call is alike.
                self._run_cycles = k.compiled_run_cycles(*args)
            reached = self._run_cycles(*args)
        switched = int(self.n_switched[0])
        if switched:
            self.n_switched[0] = 0
            for r in self.switched[:switched].tolist():
                self.genomes[r] = self.scheduled.pop(r)
        return reached
