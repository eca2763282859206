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
from numba import njit

from marbctl.engine import kernel as k
from marbctl.engine.arena import _AT, _ID, _INITIAL, _N_STATES, Arena
from marbctl.engine.genome import from_genome, to_genome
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
        self.arena = Arena(rows=4096)  # a run's first few hundred events without growing
        self.empty = self.arena.add(to_genome(EMPTY))
        # Each robot's genome id, then its scheduled genome's (-1: none, see schedule): one
        # array, as the map rows that _load_maps writes from it are.
        self._held = np.full(2 * n, -1, dtype=np.int64)
        self.held = self._held[:n]
        self.held[:] = self.empty
        self._next_held = self._held[n:]
        # q0's id (0: empty); the map from state ids to arena rows, rmap, is set below.
        self.initial = np.zeros(n, dtype=np.int32)
        # Robots whose map rows are stale: rows 0..n-1 their genome's, n..2n-1 their scheduled's.
        self._dirty = np.zeros(2 * n, dtype=np.bool_)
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
        # Scheduled genomes (see schedule): each robot's map row and q0. The map rows of the
        # genomes and of the scheduled ones are one array, written in one call.
        self._maps = np.full((2 * n, 256), -1, dtype=np.int32)
        self.rmap = self._maps[:n]
        self.next_rmap = self._maps[n:]
        self.next_initial = np.zeros(n, dtype=np.int32)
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

    @property
    def genomes(self) -> list[Automaton]:
        """Each robot's current genome as an automaton (one object per genome id)."""
        return [self.automaton(int(g)) for g in self.held]

    def automaton(self, g: int) -> Automaton:
        """Genome g of the arena as an automaton, built once."""
        a = self._automata.get(g)
        if a is None:
            a = self._automata[g] = from_genome(self.arena.genome(g))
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
        """Give robot ``robots[j]`` the genome ``ids[j]``, in order; its own genome is no change
        at all.

        The robot keeps its state if that id exists in the new genome (its running action goes
        on); otherwise its state becomes the genome's q0 and the next step counts as a change of
        state. An empty genome leaves the robot with no state and no running action. Its map
        rows wait for the next kernel call: a genome replaced again in the same cycle
        (reproduction, then restore, then mutation) is never loaded.
        """
        a = self.arena.arrays
        _assign(
            a.genomes,
            a.members,
            a.states,
            self.held,
            self.initial,
            self.state,
            self.fresh,
            self.act_kind,
            self.act_left,
            self.sensing.settled,
            self._dirty,
            robots,
            ids,
        )

    def compact(self, holders: np.ndarray) -> np.ndarray:
        """Drop the arena's genomes that no robot, scheduled change or entry of ``holders``
        (ids, -1 for none) holds: the arena is rewritten with the rest renumbered, and so are
        the robots' and the scheduled genomes (their maps rewritten before the kernel runs).

        Returns:
            The new id of each old one, -1 for a dropped genome.
        """
        scheduled = self._next_held >= 0
        keep = np.concatenate(
            [self.held, self._next_held[scheduled], holders[holders >= 0], [self.empty]]
        )
        renumbered = self.arena.compact(keep)
        self.held[:] = renumbered[self.held]
        self._next_held[scheduled] = renumbered[self._next_held[scheduled]]
        self.empty = int(renumbered[self.empty])
        self._automata = {
            int(renumbered[g]): a for g, a in self._automata.items() if renumbered[g] >= 0
        }
        self._dirty[: self.n] = True
        self._dirty[self.n :] = scheduled
        return renumbered

    def schedule(self, robot: int, g: int, cycle: int) -> None:
        """Give a robot genome ``g`` after cycle ``cycle`` of the next kernel call, if that call
        runs past it; otherwise it stays scheduled (see :meth:`cancel`).

        The change follows :meth:`assign`'s rule, inside the kernel, so that a robot's own
        mutation on its own phase needs no return to Python. ``g`` must differ from the current
        genome.
        """
        self._next_held[robot] = g
        self.next_initial[robot] = self.arena.arrays.genomes[g, _INITIAL]
        self._dirty[self.n + robot] = True
        self.switch_at[robot] = cycle

    def cancel(self, robot: int) -> None:
        """Drop a robot's scheduled genome (no-op if it has none)."""
        if self._next_held[robot] >= 0:
            self._next_held[robot] = -1
            self._dirty[self.n + robot] = False
            self.switch_at[robot] = 0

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
        a = self.arena.arrays
        _load_maps(a.genomes, a.members, a.states, self._held, self._dirty, self._maps)
        recording = self._no_recording
        if rec_poses is not None and rec_sensors is not None and rec_states is not None:
            recording = k.Recording(poses=rec_poses, sensors=rec_sensors, states=rec_states)
        record = recording is not self._no_recording
        program = self._program
        if (
            program is None
            or program.states is not a.states
            or program.transitions is not a.transitions
            or program.code is not a.code
        ):
            # (An array of the arena is replaced when it grows.)
            program = k.Program(
                a.states,
                a.transitions,
                a.code,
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
            robots = self.switched[:switched]
            self.held[robots] = self._next_held[robots]
            self._next_held[robots] = -1
        return reached


@njit(cache=True)
def _state_row(genomes: np.ndarray, members: np.ndarray, states: np.ndarray, g: int, q: int) -> int:
    """The arena row of genome g's state of id q, -1 if it has none."""
    lo = genomes[g, _AT]
    found = -1
    for m in range(genomes[g, _N_STATES]):
        if states[members[lo + m], _ID] == q:
            found = members[lo + m]
            break
    return found


@njit(cache=True)
def _assign(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    held: np.ndarray,
    initial: np.ndarray,
    state: np.ndarray,
    fresh: np.ndarray,
    act_kind: np.ndarray,
    act_left: np.ndarray,
    settled: np.ndarray,
    dirty: np.ndarray,
    robots: np.ndarray,
    ids: np.ndarray,
) -> None:
    # Swarm.assign's rule, as the kernel applies it to a scheduled genome (kernel.run_cycles).
    for j in range(len(robots)):
        i = robots[j]
        g = ids[j]
        if g == held[i]:
            continue
        held[i] = g
        settled[i] = False
        dirty[i] = True
        q0 = genomes[g, _INITIAL]
        initial[i] = q0
        if genomes[g, _N_STATES] == 0:
            state[i] = 0
            fresh[i] = True
            act_kind[i] = k.ACT_NONE
            act_left[i] = 0
        elif _state_row(genomes, members, states, g, state[i]) < 0:
            state[i] = q0
            fresh[i] = True


@njit(cache=True)
def _load_maps(
    genomes: np.ndarray,
    members: np.ndarray,
    states: np.ndarray,
    held: np.ndarray,
    dirty: np.ndarray,
    maps: np.ndarray,
) -> None:
    # Map row r of each dirty r: the arena row of each state id of genome held[r].
    for r in range(len(dirty)):
        if not dirty[r]:
            continue
        dirty[r] = False
        for q in range(256):
            maps[r, q] = -1
        g = held[r]
        lo = genomes[g, _AT]
        for m in range(genomes[g, _N_STATES]):
            row = members[lo + m]
            maps[r, states[row, _ID]] = row
