"""The swarm's state between kernel calls: per-robot arrays and genomes.

Both a whole run (:mod:`marbctl.engine.evolution`) and a replay (:mod:`marbctl.engine.replay`)
drive the kernel through this class; it owns the rule of a genome change (docs/model.md: the
robot keeps its state if the id still exists, else it goes to q0 as a change of state).

The robots' genomes are ids in the swarm's genome arena (:mod:`marbctl.engine.arena`), whose
state, transition and code rows the kernel reads as its program: a robot's map from state id to
row points into the arena, rewritten (in one compiled call) before the kernel runs after its
genome changed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from marbctl.engine import compiled
from marbctl.engine import kernel as k
from marbctl.engine.arena import Arena
from marbctl.engine.events import DONE, STAGE, cycle_events, give, load_maps, new_events
from marbctl.engine.genome import to_genome
from marbctl.engine.settings import Settings
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.world.field import Field
from marbctl.world.sensors import sensor_tables


class Swarm:
    """All robots of one world: poses, control state, fitness, counters and genomes.

    Attributes:
        poses: (robots, 3) float64 x mm, y mm, heading degrees.
        arena: the swarm's genomes; held: (robots,) int64 the id of each robot's genome in it
            (:attr:`genomes` as automata).
        state: (robots,) int32 current state id, 0 for none; fresh: (robots,) bool, the next
            step counts as a change of state; act_kind, act_left: (robots,) the running action.
        rmap, initial: each robot's state id -> arena state row (robots, 256), and its q0's id
            (0 for an empty automaton).
        fitness: (robots,) float64.
        stored, has_stored: (robots,) the Memory Genome's fitness and whether there is one.
        inherited: (robots,) under memory_value = "earned", the inherited part of the fitness
            (see kernel.Robots).
        collisions, gate_passes, moving, blocked, matings: (robots,) int64 cumulative counters
            (blocked: cycles with a blocked step, whatever the collision_count rule; matings:
            reproductions received, see kernel.Counters).
        snap_offset, evap_offset: (robots,) int64 each robot's snapshot and evaporation phase.
        next_mate, mates, n_mates, partners, n_partners: under mating = "encounter", the first
            cycle each robot may mate, and the robots that mate in a cycle with their partners
            (see kernel.Robots).
        cfg, world, robots, sensing, counters, events: the kernel's groups
            (marbctl.engine.kernel, marbctl.engine.events); robots, counters and events hold the
            very arrays above, so they are updated in place, never rebound (a run gives events
            its draws and log before its first block).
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
        compiled.check()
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
        self.arena = Arena(rows=4096)  # a run's first few hundred events without growing
        self.empty = self.arena.add_empty()
        # The genome events' state (marbctl.engine.events): each robot's genome id, its Memory
        # Genome's, the robots whose map rows are stale, a run's buffered draws.
        self.events = new_events(n, settings.parents)
        self.held = self.events.held
        self.held[:] = self.empty
        # q0's id (0: empty); the map from state ids to arena rows, rmap, is set below.
        self.initial = np.zeros(n, dtype=np.int32)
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
        self.rmap = np.full((n, 256), -1, dtype=np.int32)
        self._automata: dict[int, Automaton] = {self.empty: EMPTY}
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

    @property
    def genomes(self) -> list[Automaton]:
        """Each robot's current genome as an automaton (one object per genome id)."""
        return [self.automaton(int(g)) for g in self.held]

    def automaton(self, g: int) -> Automaton:
        """Genome g of the arena as an automaton, built once."""
        a = self._automata.get(g)
        if a is None:
            a = self._automata[g] = self.arena.automaton(g)
        return a

    def add(self, a: Automaton, sources: Sequence[int] = ()) -> int:
        """Add the automaton ``a`` to the arena (reusing the rows of the genomes ``sources``);
        its id."""
        g = self.arena.add(to_genome(a), sources)
        self._automata.setdefault(g, a)
        return g

    def set_genome(self, robot: int, a: Automaton) -> None:
        """Give a robot the genome ``a`` (:meth:`assign`); an equal genome is no change at
        all."""
        g = self.add(a, [int(self.held[robot])])
        self.assign(np.array([robot], dtype=np.int64), np.array([g], dtype=np.int64))

    def assign(self, robots: np.ndarray, ids: np.ndarray) -> None:
        """Give robot ``robots[j]`` the genome ``ids[j]``, in order, by the rule of a genome
        change (:func:`marbctl.engine.events.assign`); its map rows wait for the next kernel
        call."""
        give(self.arena.arrays, self.program(), self.robots, self.sensing, self.events, robots, ids)

    def compact(self, holders: np.ndarray) -> np.ndarray:
        """Drop the arena's genomes that no robot and no entry of ``holders`` (ids, -1 for none)
        holds: the arena is rewritten with the rest renumbered, and so are the robots' genomes
        and their Memory Genomes (their maps rewritten before the kernel runs).

        Returns:
            The new id of each old one, -1 for a dropped genome.
        """
        memory = self.events.memory
        kept = memory >= 0
        keep = np.concatenate([self.held, memory[kept], holders[holders >= 0], [self.empty]])
        renumbered = self.arena.compact(keep)
        self.held[:] = renumbered[self.held]
        memory[kept] = renumbered[memory[kept]]
        self.empty = int(renumbered[self.empty])
        self._automata = {
            int(renumbered[g]): a for g, a in self._automata.items() if renumbered[g] >= 0
        }
        self.events.dirty[:] = True
        return renumbered

    def program(self) -> k.Program:
        """The kernel's :class:`~marbctl.engine.kernel.Program` of the arena as it is, the
        robots' stale map rows rewritten."""
        a = self.arena.arrays
        load_maps(a.genomes, a.members, a.states, self.held, self.events.dirty, self.rmap)
        program = self._program
        if (
            program is None
            or program.states is not a.states
            or program.transitions is not a.transitions
            or program.code is not a.code
        ):
            # (An array of the arena is replaced when it grows.)
            program = k.Program(a.states, a.transitions, a.code, self.rmap, self.initial)
            self._program = program
        return program

    def run(
        self,
        t_start: int,
        t_end: int,
        rec_poses: np.ndarray | None = None,
        rec_sensors: np.ndarray | None = None,
        rec_states: np.ndarray | None = None,
    ) -> int:
        """Advance cycles ``t_start .. t_end`` (see kernel.run_cycles): with the current genomes,
        or in a run (Config.evolve) with each cycle's genome events.

        Returns:
            The last cycle run: ``t_end``, or one after which the caller has to act (see
            kernel.run_cycles).
        """
        recording = self._no_recording
        if rec_poses is not None and rec_sensors is not None and rec_states is not None:
            recording = k.Recording(poses=rec_poses, sensors=rec_sensors, states=rec_states)
        record = recording is not self._no_recording
        args = (
            t_start,
            t_end,
            self.cfg,
            self.world,
            self.program(),
            self.robots,
            self.sensing,
            self.counters,
            record,
            recording,
            self.arena.arrays,
            self.events,
        )
        if record:
            # A recorded window's arrays come from the caller: the dispatcher checks their types.
            reached: int = k.run_cycles(*args)
        else:
            if self._run_cycles is None:
                # Typed once: the groups keep their arrays' types, so every later call is alike.
                self._run_cycles = k.compiled_run_cycles(*args)
            reached = self._run_cycles(*args)
        return reached

    def cycle_events(self, t: int) -> bool:
        """Go on with cycle t's genome events where they stopped (``events.progress``); False if
        they stopped again (:func:`marbctl.engine.events.cycle_events`)."""
        progress = self.events.progress
        return bool(
            cycle_events(
                t,
                int(progress[STAGE]),
                int(progress[DONE]),
                self.cfg,
                self.arena.arrays,
                self.program(),
                self.robots,
                self.sensing,
                self.counters,
                self.events,
            )
        )
