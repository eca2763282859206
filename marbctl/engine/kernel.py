"""The compiled cycle kernel: a swarm of compiled automata through a block of cycles.

One call advances all robots from cycle ``t_start`` to ``t_end`` (inclusive): sensing, the
automaton step, actions and their budgets, motion with blocked-motion collisions, gate passes,
fitness snapshots with the Memory Genome's store, and evaporation, exactly as docs/model.md
("The engine") describes; in a run, each cycle ends with its genome events (mutation,
reproduction, restore: :mod:`marbctl.engine.events`), compiled operators over the swarm's genome
arena called from the kernel itself, so the caller sees the kernel return only for records, for
room and for draws. The kernel takes arrays and returns its results in them, in named groups
(NamedTuples of arrays, which numba passes as one argument each): the run's :data:`Config` (one
field per row of :data:`SETTING_SLOTS`), the :class:`World`, the :class:`Program` (the compiled
states of the swarm's genome arena, :mod:`marbctl.engine.arena`, plus each robot's map from state
id to state row), the :class:`Robots`' state, their :class:`Counters`, a replay's
:class:`Recording`, and the arena and the events' state (:class:`marbctl.engine.events.Events`).
A new per-robot quantity is a field of one group; a new reading is a row of the table.
"""

from __future__ import annotations

import math
from collections import namedtuple
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
from numba import njit, typeof

from marbctl.engine.arena import Arrays
from marbctl.engine.codes import (
    ACT_LEFT,
    ACT_MOVE,
    ACT_NONE,
    ACT_RIGHT,
    MOVE,
    OP_AND,
    OP_DISSIM,
    OP_EQ,
    OP_FALSE,
    OP_GE,
    OP_GT,
    OP_LE,
    OP_LT,
    OP_NE,
    OP_SIM,
    OP_TRUE,
    STOP,
    TURN_RIGHT,
)
from marbctl.engine.events import (
    DONE,
    NEEDED,
    PENDING,
    STAGE,
    STORE,
    STREAM,
    TAKE,
    Events,
    cycle_events,
)
from marbctl.world.sensors import (
    ALL_SENSORS,
    DEG,
    SENSORS,
    heading_vectors,
    segment_distance2,
    sense_robot,
)

if TYPE_CHECKING:
    from marbctl.engine.settings import Settings
    from marbctl.world.field import Field

#: The files this module's compiled code compiles in (marbctl.engine.compiled).
COMPILED_IN = {
    "engine/codes.py": "5c94b703a5e33722ab138d016b60d0b6b8ab9554bd4912a78c1e60e185c6563b",
    "engine/events.py": "1341dfc7f15343251196ec0672acc737c40dc2bb7b0018514d7e969ff8671d96",
    "world/sensors.py": "baeb8f139273bd1df3360729c071019e2ad20dff7b90d298be9f8240133e465d",
}

COLLISION_BLOCKED = 0
COLLISION_CONTACT = 1
COLLISION_SNAPSHOT = 2

MOVE_STEP_MM = 4
TURN_STEP_DEG = 10
COLLISION_PENALTY = 3
GATE_REWARD = 10

# How collision_count's readings reach the kernel.
_COLLISION_RULES = {
    "blocked_cycle": COLLISION_BLOCKED,
    "contact": COLLISION_CONTACT,
    "snapshot": COLLISION_SNAPSHOT,
}

#: Every setting the kernel reads: its name in :data:`Config`, its type there, and how it derives
#: from the run's settings and field. A new reading is one row here and its use in run_cycles.
SETTING_SLOTS: dict[str, tuple[type, Callable[[Settings, Field], Any]]] = {
    "t_snap": (int, lambda s, f: s.t_snap),
    "t_evap": (int, lambda s, f: s.t_evap),
    "evaporation": (float, lambda s, f: s.evaporation),
    "radius": (float, lambda s, f: s.body_radius),
    "every_step": (bool, lambda s, f: s.action_restart == "every_step"),
    "collision": (int, lambda s, f: _COLLISION_RULES[s.collision_count]),
    "need_moved": (bool, lambda s, f: s.move_credit == "moved"),
    "slide": (bool, lambda s, f: s.contact == "slide"),
    "int_fitness": (bool, lambda s, f: s.fitness_arithmetic == "int"),
    "move_state": (bool, lambda s, f: s.move_op == "state"),
    "gate_task": (bool, lambda s, f: s.task == "gate_passing"),
    "use_rays": (bool, lambda s, f: s.sensor_mode == "rays"),
    "printed": (bool, lambda s, f: s.sensor_formula == "printed"),
    # With memory_store = "interval" the store happens with the restore (marbctl.engine.events).
    "memory": (bool, lambda s, f: s.memory_genome and s.memory_store == "snapshot"),
    "memory_decay": (bool, lambda s, f: s.memory_genome and s.memory_decay == "evaporate"),
    # The Memory Genome reads fitness minus Robots.inherited.
    "earned": (bool, lambda s, f: s.memory_genome and s.memory_value == "earned"),
    "has_gate": (bool, lambda s, f: f.gate is not None),
    "centre_only": (bool, lambda s, f: s.robot_sensing == "centre"),
    # Under mating = "encounter" the kernel ends a block at the first cycle where a robot mates.
    "encounter": (bool, lambda s, f: s.mating == "encounter" and s.parents > 1),
    "mating_range": (float, lambda s, f: s.mating_range),
    # Under encounter each robot has timers of its own phase and draws from a stream of its own.
    "own_phases": (bool, lambda s, f: s.mating == "encounter"),
    "parents": (int, lambda s, f: s.parents),
    "memory_interval": (int, lambda s, f: s.memory_interval),
    "mating_interval": (int, lambda s, f: s.mating_interval),
    # The genome events of a run (marbctl.engine.events), which a run turns on (evolve) with
    # its draws buffered; a replay keeps its genomes. log: every mating into Events.log.
    "evolve": (bool, lambda s, f: False),
    "log": (bool, lambda s, f: False),
    # The kernel stops before every cycle's genome events and leaves them to the caller
    # (Events.progress), to time them or to compare them with the kernel's.
    "defer": (bool, lambda s, f: False),
    "cycles": (int, lambda s, f: s.cycles),
    "final_apply": (bool, lambda s, f: s.final_events == "apply"),
    "mutation_interval": (int, lambda s, f: s.mutation_interval),
    "reproduction_interval": (int, lambda s, f: s.reproduction_interval),
    "memory_events": (bool, lambda s, f: s.memory_genome),
    "interval_store": (bool, lambda s, f: s.memory_genome and s.memory_store == "interval"),
    "restore_first": (bool, lambda s, f: s.memory_restore == "before_reproduction"),
    "restore_stored": (bool, lambda s, f: s.restore_fitness == "stored"),
    "cross": (bool, lambda s, f: s.recombination == "cross"),
    "lowest_index": (bool, lambda s, f: s.tie == "lowest_index"),
    "take": (int, lambda s, f: TAKE[s.reproduction_fitness]),
    "balanced": (bool, lambda s, f: s.fresh_operands == "balanced"),
}


# The kernel's settings as one immutable record, a field per slot (numba reads its fields by
# name); a namedtuple built from the table, so the table is the only place that lists them.
Config = namedtuple("Config", SETTING_SLOTS)  # type: ignore[misc]


def kernel_config(settings: Settings, field: Field) -> Any:
    """The kernel's :data:`Config` for a run with these settings in this field."""
    return Config(*(kind(derive(settings, field)) for kind, derive in SETTING_SLOTS.values()))


class World(NamedTuple):
    """What a swarm's world holds fixed: its walls, its gate, the sensor direction tables.

    Attributes:
        segments: (n, 4) float64 walls x1, y1, x2, y2, mm.
        gate: (3,) float64 gate x, y_low, y_high in mm (ignored without Config.has_gate).
        edges, rays: the sensor direction tables of marbctl.world.sensors.sensor_tables.
    """

    segments: np.ndarray
    gate: np.ndarray
    edges: np.ndarray
    rays: np.ndarray


class Program(NamedTuple):
    """The robots' automata: the compiled states of the swarm's genome arena and each robot's
    map into them.

    Attributes:
        states, transitions, code: the arena's arrays (marbctl.engine.arena.Arrays). The kernel
            reads a state row's command, par, first transition row, number of transitions and
            sensor mask (columns 0-4), a transition row's target id, first code row and number of
            code rows (columns 0-2), and code rows (operation, left, right) in postfix.
        rmap: (robots, 256) int32 the state row of each robot's state id, -1 where it has none.
        initial: (robots,) int32 id of each q0, 0 for an empty automaton.
    """

    states: np.ndarray
    transitions: np.ndarray
    code: np.ndarray
    rmap: np.ndarray
    initial: np.ndarray


class Robots(NamedTuple):
    """Each robot's state between cycles; the kernel updates it in place.

    Attributes:
        poses: (robots, 3) float64 x mm, y mm, heading degrees.
        state: (robots,) int32 current state id, 0 for none.
        fresh: (robots,) bool, the next step counts as a change of state.
        act_kind, act_left: (robots,) int64 running action (ACT_*) and its remaining budget.
        fitness: (robots,) float64.
        stored, has_stored: (robots,) float64 and bool, the Memory Genome's fitness.
        inherited: (robots,) float64 under Config.earned, the part of the fitness the robot
            inherited in reproduction (the caller sets it), evaporated with the fitness; the
            Memory Genome stores and compares fitness - inherited.
        coll_snap: (robots,) int64 collisions counted since the last snapshot.
        gate_snap: (robots,) bool, the gate was passed since the last snapshot.
        blocked_prev: (robots,) bool, the robot's last cycle had a blocked step.
        snap_offset: (robots,) int64 snapshot phase of each robot, 0..t_snap - 1 (cycles).
        evap_offset: (robots,) int64 evaporation phase of each robot, 0..t_evap - 1 (cycles).
        memory_offset: (robots,) int64 Memory Genome restore phase of each robot (cycles).
        next_mate: (robots,) int64 under Config.encounter, the first cycle a robot may mate;
            the kernel moves it on for every robot that mates.
        mates: (robots,) int64, the robots that mate in the cycle whose genome events are
            under way (or wait for the caller, Events.progress), in index order: the first
            ``n_mates[0]`` entries.
        n_mates: (1,) int64 how many robots mate (the cycle's events reset it to 0).
        partners, n_partners: (robots, robots - 1) and (robots,) int64: row k holds the
            partners of robot mates[k], the first n_partners[k] entries: up to parents - 1
            robots within mating_range, nearest first (squared centre distance, ties by lower
            index).
    """

    poses: np.ndarray
    state: np.ndarray
    fresh: np.ndarray
    act_kind: np.ndarray
    act_left: np.ndarray
    fitness: np.ndarray
    stored: np.ndarray
    has_stored: np.ndarray
    inherited: np.ndarray
    coll_snap: np.ndarray
    gate_snap: np.ndarray
    blocked_prev: np.ndarray
    snap_offset: np.ndarray
    evap_offset: np.ndarray
    memory_offset: np.ndarray
    next_mate: np.ndarray
    mates: np.ndarray
    n_mates: np.ndarray
    partners: np.ndarray
    n_partners: np.ndarray


class Sensing(NamedTuple):
    """What the kernel knows of the robots' readings, kept from one block to the next.

    Readings depend on a robot's own pose and the positions of the robots within reach of it,
    nothing else: a robot that kept its pose while every robot that moved stayed out of reach
    (before and after its step) reads what it read the cycle before. Genome events between
    blocks move no robot, so what was read stays valid across them.

    Attributes:
        sensors: (robots, 7) int64 the latest readings.
        valid: (robots,) int64 bit set of the sensors whose readings are those of the robot's
            present surroundings (bit k - 1 for h_k).
        reach, reach2: (robots,) float64 the distance beyond which no robot changes the valid
            readings, and the square of it plus the body radius and a millimetre to spare.
        own_change: (robots,) bool, the pose changed in the last cycle (all, at the start).
        movers, from_x, from_y: (robots,) the robots that moved in the last cycle and where
            from, the first ``n_movers[0]`` entries.
        n_movers: (1,) int64.
        settled: (robots,) bool, the robot's last step kept its state and none of its readings
            was taken since, so its next step keeps it too (δ is a function of the state and the
            readings): the step skips the evaluation. A genome change unsettles the robot.
    """

    sensors: np.ndarray
    valid: np.ndarray
    reach: np.ndarray
    reach2: np.ndarray
    own_change: np.ndarray
    movers: np.ndarray
    from_x: np.ndarray
    from_y: np.ndarray
    n_movers: np.ndarray
    settled: np.ndarray


def new_sensing(n: int) -> Sensing:
    """The :class:`Sensing` of ``n`` robots before their first cycle: nothing read yet."""
    return Sensing(
        sensors=np.zeros((n, SENSORS), dtype=np.int64),
        valid=np.zeros(n, dtype=np.int64),
        reach=np.zeros(n),
        reach2=np.zeros(n),
        own_change=np.ones(n, dtype=np.bool_),
        movers=np.empty(n, dtype=np.int64),
        from_x=np.empty(n),
        from_y=np.empty(n),
        n_movers=np.zeros(1, dtype=np.int64),
        settled=np.zeros(n, dtype=np.bool_),
    )


class Counters(NamedTuple):
    """Cumulative per-robot counts, (robots,) int64 each; the kernel adds to them.

    Attributes:
        collisions: collisions under the collision_count rule.
        gate_passes: passes through the gate.
        moving: cycles with a step that moved.
        blocked: cycles with a blocked step, whatever the collision_count rule (the exploit
            guard's measure of pressing against obstacles).
        matings: reproductions the robot took part in as the receiver.
    """

    collisions: np.ndarray
    gate_passes: np.ndarray
    moving: np.ndarray
    blocked: np.ndarray
    matings: np.ndarray


class Recording(NamedTuple):
    """What a replay records of each cycle (empty arrays, and ``record`` false, otherwise).

    Attributes:
        poses: (cycles + 1, robots, 3) poses after each cycle at row t - t_start + 1.
        sensors: (cycles, robots, 7) readings of each cycle.
        states: (cycles, robots) state id after each step, 0 for none.
    """

    poses: np.ndarray
    sensors: np.ndarray
    states: np.ndarray


# Condition evaluation is inlined into run_cycles by numba (inline="always"): a compiled call
# with array arguments increments and decrements each array's reference count, two atomic
# operations per array, and per transition evaluated that was a third of the kernel's time. The
# loop over a state's transitions around it (δ) is written out in run_cycles itself: numba gives
# an inlined function's array parameters references of their own, taken before its loop and
# dropped after it: eight atomic operations per robot-step, 8-28 % of the kernel's time.
@njit(cache=True, inline="always")
def evaluate(
    code: np.ndarray, start: int, length: int, v: np.ndarray, i: int, stack: np.ndarray
) -> bool:
    """Evaluate one compiled condition for robot ``i``'s readings.

    Args:
        code: (W, 3) int32 the arena's code rows.
        start, length: the condition's words.
        v: (robots, 7) the sensor readings; row i is used.
        i: the robot.
        stack: scratch, at least ``length`` entries.
    """
    sp = 0
    for c in range(start, start + length):
        op = code[c, 0]
        if op == OP_FALSE:
            stack[sp] = 0
            sp += 1
        elif op == OP_TRUE:
            stack[sp] = 1
            sp += 1
        elif op <= OP_DISSIM:
            a = np.int64(code[c, 1])
            b = np.int64(code[c, 2])
            if a < 0:
                a = v[i, -a - 1]
            if b < 0:
                b = v[i, -b - 1]
            if op == OP_LT:
                r = a < b
            elif op == OP_GT:
                r = a > b
            elif op == OP_LE:
                r = a <= b
            elif op == OP_GE:
                r = a >= b
            elif op == OP_EQ:
                r = a == b
            elif op == OP_NE:
                r = a != b
            elif op == OP_SIM:
                r = abs(a - b) <= 5
            else:
                r = abs(a - b) > 5
            stack[sp] = 1 if r else 0
            sp += 1
        elif op == OP_AND:
            sp -= 1
            stack[sp - 1] = stack[sp - 1] & stack[sp]
        else:
            sp -= 1
            stack[sp - 1] = stack[sp - 1] | stack[sp]
    return stack[0] != 0


@njit(cache=True)
def first_overlap(
    i: int, x: float, y: float, poses: np.ndarray, segments: np.ndarray, radius: float
) -> int:
    """The first object robot ``i`` (body radius ``radius`` mm, like every robot) would
    overlap with its centre at (x, y), or -1.

    Returns:
        A segment index k (walls come first), or n_segments + j for robot j, or -1 if free.
    """
    r2 = radius * radius
    d2 = (2.0 * radius) * (2.0 * radius)
    near = radius + 1.0
    for k in range(segments.shape[0]):
        x1 = segments[k, 0]
        y1 = segments[k, 1]
        x2 = segments[k, 2]
        y2 = segments[k, 3]
        # A bounding-box test first (a millimetre to spare against rounding): most walls are far.
        if (
            x < min(x1, x2) - near
            or x > max(x1, x2) + near
            or y < min(y1, y2) - near
            or y > max(y1, y2) + near
        ):
            continue
        if segment_distance2(x, y, x1, y1, x2, y2) < r2:
            return k
    for j in range(poses.shape[0]):
        if j == i:
            continue
        dx = x - poses[j, 0]
        dy = y - poses[j, 1]
        if dx * dx + dy * dy < d2:
            return segments.shape[0] + j
    return -1


@njit(cache=True)
def run_cycles(
    t_start: int,
    t_end: int,
    cfg: Any,
    world: World,
    program: Program,
    robots: Robots,
    sensing: Sensing,
    counters: Counters,
    record: bool,
    recording: Recording,
    arena: Arrays,
    events: Events,
) -> int:
    """Advance the swarm through cycles ``t_start .. t_end`` (inclusive, numbered from 1).

    Under Config.evolve, each cycle in which some robot has a genome event ends with the
    cycle's events (:func:`marbctl.engine.events.cycle_events`); under Config.encounter they
    include the matings of the robots that may mate (their ``next_mate`` has come) and have
    another robot's centre within ``mating_range``, with up to p − 1 of them as partners
    (``robots.mates``). The block ends early after a cycle whose events stopped for room in
    the arena or values in a stream's buffer (``events.progress`` says where), or after which
    the mating log (Config.log) has room for fewer than one mating per robot. Events that
    stopped in cycle ``t_start - 1`` go on before the block's first cycle (the caller makes the
    room, then calls with ``t_end = t_start - 1`` to finish them alone).

    Args:
        t_start, t_end: the block's first and last cycle.
        cfg: the :data:`Config` of the run (:func:`kernel_config`).
        world: the walls.
        program: the automata, the robots' maps rewritten where a genome changes.
        robots, sensing, counters: updated in place.
        record: fill ``recording``'s arrays (and read every sensor each cycle).
        recording: the replay's arrays.
        arena, events: the genome arena (program's states, transitions and code are its
            arrays) and the events' state, appended to and updated in place.

    Returns:
        The last cycle run: ``t_end``, or a cycle after which the caller has to act.
    """
    segments = world.segments
    gate = world.gate
    edges = world.edges
    rays = world.rays
    states = program.states
    transitions = program.transitions
    code = program.code
    rmap = program.rmap
    initial = program.initial
    poses = robots.poses
    state = robots.state
    fresh = robots.fresh
    act_kind = robots.act_kind
    act_left = robots.act_left
    fitness = robots.fitness
    stored = robots.stored
    has_stored = robots.has_stored
    inherited = robots.inherited
    coll_snap = robots.coll_snap
    gate_snap = robots.gate_snap
    blocked_prev = robots.blocked_prev
    snap_offset = robots.snap_offset
    evap_offset = robots.evap_offset
    memory_offset = robots.memory_offset
    next_mate = robots.next_mate
    mates = robots.mates
    n_mates = robots.n_mates
    partners = robots.partners
    n_partners = robots.n_partners
    held = events.held
    memory_ids = events.memory
    mutation_offset = events.mutation_offset
    collisions = counters.collisions
    gate_passes = counters.gate_passes
    moving = counters.moving
    blocked_cycles = counters.blocked
    rec_poses = recording.poses
    rec_sensors = recording.sensors
    rec_states = recording.states
    n = poses.shape[0]
    t_snap = cfg.t_snap
    t_evap = cfg.t_evap
    evaporation = cfg.evaporation
    radius = cfg.radius
    every_step = cfg.every_step
    counting = cfg.collision
    need_moved = cfg.need_moved
    slide = cfg.slide
    int_fitness = cfg.int_fitness
    move_state = cfg.move_state
    gate_task = cfg.gate_task
    use_rays = cfg.use_rays
    printed = cfg.printed
    memory = cfg.memory
    has_gate = cfg.has_gate
    centre_only = cfg.centre_only
    memory_decay = cfg.memory_decay
    earned = cfg.earned
    encounter = cfg.encounter
    mating_range = cfg.mating_range
    mating_range2 = mating_range * mating_range
    own_phases = cfg.own_phases
    group_size = cfg.parents - 1
    memory_interval = cfg.memory_interval
    mating_interval = cfg.mating_interval
    evolve = cfg.evolve
    mutation_interval = cfg.mutation_interval
    clock_reproduction = not own_phases and cfg.parents > 1
    reproduction_interval = cfg.reproduction_interval
    memory_events = cfg.memory_events
    logging = cfg.log
    defer = cfg.defer
    log_room = events.log.shape[0] - n
    n_segments = segments.shape[0]
    gx = gate[0]

    ch = np.empty(n)
    sh = np.empty(n)
    sensors = sensing.sensors
    work = np.empty((8, 8))
    ray_work = np.empty((2, SENSORS * rays.shape[1]))
    stack = np.empty(max(code.shape[0], 1), dtype=np.int8)
    tried = np.zeros(n, dtype=np.bool_)
    near_d2 = np.empty(n)
    moved = np.zeros(n, dtype=np.bool_)
    # A robot that found no one within mating_range skips its next scans while no robot can
    # have come within range: the gap to the nearest closes by at most 2 * MOVE_STEP_MM in a
    # cycle with movement (a step or a slide is at most MOVE_STEP_MM long). apart[i] is how far
    # beyond the range (less a millimetre) its nearest robot was, at the count of such cycles
    # scanned_at[i]; a negative value makes it scan.
    apart = np.full(n, -1.0)
    scanned_at = np.zeros(n, dtype=np.int64)
    moving_cycles = 0

    # cos/sin of each heading, recomputed only when a robot turns (the same expression as
    # heading_vectors, so the values are those of a fresh computation).
    heading_vectors(poses, ch, sh)
    # Sensing is lazy (see Sensing): a robot reads only the sensors its current state's
    # conditions read (none in a state without transitions, none without an automaton) and
    # that are not still valid; the reach of the readings taken is sense_robot's bound beyond
    # which no robot changes them.
    own_change = sensing.own_change
    valid = sensing.valid
    reach = sensing.reach
    reach2 = sensing.reach2
    movers = sensing.movers
    from_x = sensing.from_x
    from_y = sensing.from_y
    n_movers = sensing.n_movers[0]
    settled = sensing.settled
    # The events of the cycle before the block, where they stopped for the caller to make room
    # or refill (events.progress), go on first; so a run's events need no compiled entry point
    # of their own (whose machine code a worker would load as well).
    progress = events.progress
    pending = progress[PENDING]
    if pending > 0 and pending == t_start - 1:
        if not cycle_events(
            pending,
            progress[STAGE],
            progress[DONE],
            cfg,
            arena,
            program,
            robots,
            sensing,
            counters,
            events,
        ):
            return pending
        if logging and events.n_log[0] > log_room:
            return pending
    for t in range(t_start, t_end + 1):
        for i in range(n):
            if valid[i] != 0:
                stale = own_change[i]
                if not stale:
                    px = poses[i, 0]
                    py = poses[i, 1]
                    r2 = reach2[i]
                    for m in range(n_movers):
                        j = movers[m]
                        ax = poses[j, 0] - px
                        ay = poses[j, 1] - py
                        bx = from_x[m] - px
                        by = from_y[m] - py
                        if ax * ax + ay * ay < r2 or bx * bx + by * by < r2:
                            stale = True
                            break
                if stale:
                    valid[i] = 0
                    reach[i] = 0.0
            if record:
                need = ALL_SENSORS
            elif initial[i] > 0:
                need = states[rmap[i, state[i]], 4]
            else:
                need = 0
            missing = need & ~valid[i]
            if missing != 0:
                bound = sense_robot(
                    i,
                    poses,
                    ch,
                    sh,
                    segments,
                    edges,
                    rays,
                    use_rays,
                    printed,
                    radius,
                    centre_only,
                    missing,
                    work,
                    ray_work,
                    sensors,
                )
                valid[i] |= missing
                settled[i] = False
                reach[i] = max(reach[i], bound)
                reach2[i] = (reach[i] + radius + 1.0) * (reach[i] + radius + 1.0)
        n_movers = 0
        for i in range(n):
            # The automaton step (sensing is done for everyone, so stepping and moving robot by
            # robot is the same as stepping all, then moving all).
            if initial[i] > 0:
                q = state[i]
                # δ(q, v): the target of the first transition whose condition holds, else q0;
                # a settled robot's is q (Sensing.settled).
                if settled[i]:
                    new = q
                else:
                    p = rmap[i, q]
                    new = initial[i]
                    first = states[p, 2]
                    for t_row in range(first, first + states[p, 3]):
                        if evaluate(
                            code, transitions[t_row, 1], transitions[t_row, 2], sensors, i, stack
                        ):
                            new = transitions[t_row, 0]
                            break
                    settled[i] = new == q
                changed = fresh[i] or new != q
                fresh[i] = False
                state[i] = new
                if changed or every_step:
                    p = rmap[i, new]
                    cmd = states[p, 0]
                    if cmd <= TURN_RIGHT:
                        act_kind[i] = cmd + 1
                        act_left[i] = states[p, 1]
                    elif cmd == STOP:
                        act_kind[i] = ACT_NONE
                        act_left[i] = 0
            # One cycle of the running action.
            tried[i] = False
            moved[i] = False
            own_change[i] = False
            blocked = False
            kind_i = act_kind[i]
            if kind_i == ACT_MOVE:
                s = min(MOVE_STEP_MM, act_left[i])
                act_left[i] -= s
                if act_left[i] == 0:
                    act_kind[i] = ACT_NONE
                tried[i] = True
                x = poses[i, 0]
                y = poses[i, 1]
                mx = s * ch[i]
                my = s * sh[i]
                nx = x + mx
                ny = y + my
                hit = first_overlap(i, nx, ny, poses, segments, radius)
                go = hit < 0
                if not go:
                    blocked = True
                    if slide:
                        if hit < n_segments:
                            ax = segments[hit, 0]
                            ay = segments[hit, 1]
                            dx = segments[hit, 2] - ax
                            dy = segments[hit, 3] - ay
                            u = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
                            if u < 0.0:
                                u = 0.0
                            elif u > 1.0:
                                u = 1.0
                            ox = ax + u * dx
                            oy = ay + u * dy
                        else:
                            ox = poses[hit - n_segments, 0]
                            oy = poses[hit - n_segments, 1]
                        nnx = x - ox
                        nny = y - oy
                        norm = np.sqrt(nnx * nnx + nny * nny)
                        nnx = nnx / norm
                        nny = nny / norm
                        md = mx * nnx + my * nny
                        if md < 0.0:
                            nx = x + (mx - md * nnx)
                            ny = y + (my - md * nny)
                            go = first_overlap(i, nx, ny, poses, segments, radius) < 0
                if go and (nx != x or ny != y):
                    if has_gate and (x < gx) != (nx < gx):
                        yc = y + (ny - y) * (gx - x) / (nx - x)
                        if gate[1] < yc < gate[2]:
                            gate_passes[i] += 1
                            gate_snap[i] = True
                    movers[n_movers] = i
                    from_x[n_movers] = x
                    from_y[n_movers] = y
                    n_movers += 1
                    poses[i, 0] = nx
                    poses[i, 1] = ny
                    own_change[i] = True
                    moved[i] = True
                    moving[i] += 1
            elif kind_i in (ACT_LEFT, ACT_RIGHT):
                s = min(TURN_STEP_DEG, act_left[i])
                act_left[i] -= s
                if act_left[i] == 0:
                    act_kind[i] = ACT_NONE
                h = poses[i, 2]
                if kind_i == ACT_LEFT:
                    h = h + s
                    if h >= 360.0:
                        h -= 360.0
                else:
                    h = h - s
                    if h < 0.0:
                        h += 360.0
                poses[i, 2] = h
                own_change[i] = True
                ch[i] = math.cos(h * DEG)
                sh[i] = math.sin(h * DEG)
            if blocked:
                blocked_cycles[i] += 1
                count = True
                if counting == COLLISION_CONTACT:
                    count = not blocked_prev[i]
                elif counting == COLLISION_SNAPSHOT:
                    count = coll_snap[i] == 0
                if count:
                    collisions[i] += 1
                    coll_snap[i] += 1
            blocked_prev[i] = blocked

        if record:
            row = t - t_start
            for i in range(n):
                for k in range(3):
                    rec_poses[row + 1, i, k] = poses[i, k]
                for k in range(SENSORS):
                    rec_sensors[row, i, k] = sensors[i, k]
                rec_states[row, i] = state[i]

        # Phases lie in 0..interval - 1: robot i's event falls where t mod interval is its phase.
        snap_phase = t % t_snap
        for i in range(n):
            if snap_offset[i] == snap_phase:
                if move_state:
                    credit = state[i] > 0 and states[rmap[i, state[i]], 0] == MOVE
                else:
                    credit = tried[i]
                if need_moved:
                    credit = credit and moved[i]
                snap = (1 if credit else 0) - COLLISION_PENALTY * coll_snap[i]
                if gate_task and gate_snap[i]:
                    snap += GATE_REWARD
                fitness[i] += snap
                coll_snap[i] = 0
                gate_snap[i] = False
                value = fitness[i] - inherited[i] if earned else fitness[i]
                if memory and value > 0.0 and (not has_stored[i] or value > stored[i]):
                    stored[i] = value
                    has_stored[i] = True
                    memory_ids[i] = held[i]
        evap_phase = t % t_evap
        for i in range(n):
            if evap_offset[i] == evap_phase:
                f = fitness[i] / evaporation
                if int_fitness:
                    f = float(np.trunc(f))
                fitness[i] = f
                if earned:
                    f = inherited[i] / evaporation
                    if int_fitness:
                        f = float(np.trunc(f))
                    inherited[i] = f
                if memory_decay and has_stored[i]:
                    f = stored[i] / evaporation
                    if int_fitness:
                        f = float(np.trunc(f))
                    stored[i] = f
        if not evolve:
            continue
        due = False
        if encounter:
            met = 0
            if n_movers > 0:
                moving_cycles += 1
            for i in range(n):
                if t >= next_mate[i]:
                    if 2 * MOVE_STEP_MM * (moving_cycles - scanned_at[i]) < apart[i]:
                        continue
                    # The robots within range, kept sorted (nearest first, ties by lower index)
                    # and cut at the group size; and the nearest robot's squared distance.
                    found = 0
                    nearest2 = np.inf
                    xi = poses[i, 0]
                    yi = poses[i, 1]
                    for j in range(n):
                        if j != i:
                            dx = poses[j, 0] - xi
                            dy = poses[j, 1] - yi
                            d2 = dx * dx + dy * dy
                            if d2 > mating_range2:
                                nearest2 = min(nearest2, d2)
                            else:
                                at = found
                                while at > 0 and near_d2[at - 1] > d2:
                                    at -= 1
                                if at < group_size:
                                    last = min(found, group_size - 1)
                                    for m in range(last, at, -1):
                                        near_d2[m] = near_d2[m - 1]
                                        partners[met, m] = partners[met, m - 1]
                                    near_d2[at] = d2
                                    partners[met, at] = j
                                    found = min(found + 1, group_size)
                    if found == 0:
                        apart[i] = math.sqrt(nearest2) - mating_range - 1.0
                        scanned_at[i] = moving_cycles
                        continue
                    next_mate[i] = t + mating_interval
                    mates[met] = i
                    n_partners[met] = found
                    met += 1
            n_mates[0] = met
            due = met > 0
        elif clock_reproduction:
            due = t % reproduction_interval == 0
        if not due:
            phase = t % mutation_interval
            for i in range(n):
                if mutation_offset[i] == phase:
                    due = True
                    break
        if not due and memory_events:
            phase = t % memory_interval
            for i in range(n):
                if memory_offset[i] == phase:
                    due = True
                    break
        if due and defer:
            progress[PENDING] = t
            progress[STAGE] = STORE
            progress[DONE] = 0
            progress[STREAM] = -2
            progress[NEEDED] = 0
            sensing.n_movers[0] = n_movers
            return t
        if due:
            if not cycle_events(
                t, STORE, 0, cfg, arena, program, robots, sensing, counters, events
            ):
                # The arena or a stream's buffer lacks room: the caller goes on (Events.progress).
                sensing.n_movers[0] = n_movers
                return t
            if logging and events.n_log[0] > log_room:
                sensing.n_movers[0] = n_movers
                return t
    sensing.n_movers[0] = n_movers
    return t_end


def _type_key(x: object) -> object:
    """What numba's type of ``x`` depends on, cheaper to compute than the type: an array's
    dtype, dimensions, layout and flags, a tuple's class and members' keys, else the class."""
    if isinstance(x, np.ndarray):
        f = x.flags
        return (x.dtype, x.ndim, f.c_contiguous, f.f_contiguous, f.writeable, f.aligned)
    if isinstance(x, tuple):
        return (type(x), *map(_type_key, x))
    return type(x)


# run_cycles' machine code by the type keys of its arguments (compiled_run_cycles).
_ENTRY_POINTS: dict[object, Callable[..., int]] = {}


def compiled_run_cycles(*args: Any) -> Callable[..., int]:
    """:func:`run_cycles`' machine code for arguments of the types of ``args``, compiled (or
    loaded from numba's cache) on first use, and kept by their type keys: typing the groups' 52
    arrays once costs about a millisecond, a run's first call.

    Calling it skips the dispatcher's typing of the arguments, about 20 us a call, against about
    7 us for unboxing them; a run under mating by encounter calls the kernel thousands of times.
    The caller must keep every argument's type: the same array dtypes, dimensions and layouts
    (the groups hold the same arrays, or arrays made alike).
    """
    key = tuple(map(_type_key, args))
    compiled = _ENTRY_POINTS.get(key)
    if compiled is None:
        compiled = _ENTRY_POINTS[key] = run_cycles.compile(tuple(typeof(a) for a in args))
    return compiled
