"""The compiled cycle kernel: a swarm of compiled automata through a block of cycles.

One call advances all robots from cycle ``t_start`` to ``t_end`` (inclusive) with fixed genomes:
sensing, the automaton step, actions and their budgets, motion with blocked-motion collisions,
gate passes, fitness snapshots with the Memory Genome's store, and evaporation, exactly as
docs/model.md ("The engine") describes. Genome events (mutation, reproduction, restore) happen
between calls, in Python. The kernel takes arrays and returns its results in them; automata
arrive as the pool of compiled states of :mod:`marbctl.engine.compile` plus each robot's map from
state id to pool entry.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from marbctl.world.sensors import (
    DEG,
    MAX_RANGE_MM,
    SENSORS,
    heading_vectors,
    segment_distance2,
    sense_robot,
)

# Commands, in the compiled ``states[..., 1]``.
MOVE = 0
TURN_LEFT = 1
TURN_RIGHT = 2
STOP = 3
IDLE = 4

# Running actions: none, or the command + 1 of Move/TurnLeft/TurnRight.
ACT_NONE = 0
ACT_MOVE = 1
ACT_LEFT = 2
ACT_RIGHT = 3

# Condition opcodes. Comparisons follow marbctl.model.condition.OPERATORS; their operands x, y are
# a number 1..255, or -k for the sensor h_k.
OP_FALSE = 0
OP_TRUE = 1
OP_LT = 2
OP_GT = 3
OP_LE = 4
OP_GE = 5
OP_EQ = 6
OP_NE = 7
OP_SIM = 8
OP_DISSIM = 9
OP_AND = 10
OP_OR = 11

# Indices into the integer configuration vector ``cfg``.
CFG_T_SNAP = 0
CFG_T_EVAP = 1
CFG_EVERY_STEP = 2
CFG_COLLISION = 3  # 0 blocked_cycle, 1 contact, 2 snapshot
CFG_MOVED = 4
CFG_SLIDE = 5
CFG_INT = 6
CFG_MOVE_STATE = 7
CFG_GATE_TASK = 8
CFG_RAYS = 9
CFG_PRINTED = 10
CFG_MEMORY = 11
CFG_HAS_GATE = 12
CFG_CENTRE_ONLY = 13  # robot_sensing = "centre"
CFG_MEMORY_DECAY = 14  # memory_decay = "evaporate"
CFG_SIZE = 15

COLLISION_BLOCKED = 0
COLLISION_CONTACT = 1
COLLISION_SNAPSHOT = 2

MOVE_STEP_MM = 4
TURN_STEP_DEG = 10
COLLISION_PENALTY = 3
GATE_REWARD = 10


@njit(cache=True)
def evaluate(
    code: np.ndarray, start: int, length: int, v: np.ndarray, i: int, stack: np.ndarray
) -> bool:
    """Evaluate one compiled condition for robot ``i``'s readings.

    Args:
        code: (W, 3) int32 the pool's code words.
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
def delta(
    states: np.ndarray,
    transitions: np.ndarray,
    code: np.ndarray,
    p: int,
    initial: int,
    v: np.ndarray,
    i: int,
    stack: np.ndarray,
) -> int:
    """δ(q, v): the target id of the first true transition of pool state ``p``, else q0's id.

    Args:
        states, transitions, code: the pool (marbctl.engine.compile), (S, 4), (T, 3), (W, 3).
        p: pool index of the current state.
        initial: id of q0.
        v: (robots, 7) sensor readings.
        i: the robot whose readings row is used.
        stack: evaluation scratch.

    Returns:
        The id of the next state.
    """
    first = states[p, 2]
    for t in range(first, first + states[p, 3]):
        if evaluate(code, transitions[t, 1], transitions[t, 2], v, i, stack):
            return transitions[t, 0]
    return initial


@njit(cache=True)
def load_maps(
    rmap: np.ndarray, robots: np.ndarray, counts: np.ndarray, ids: np.ndarray, indices: np.ndarray
) -> None:
    """Rewrite the id -> pool index rows of some robots.

    Args:
        rmap: (robots, 256) int32, updated.
        robots: (m,) the robots to rewrite.
        counts: (m,) number of states of each one's automaton.
        ids, indices: (sum(counts),) their state ids and pool indices, robot after robot.
    """
    at = 0
    for r in range(robots.shape[0]):
        row = robots[r]
        for q in range(256):
            rmap[row, q] = -1
        for s in range(at, at + counts[r]):
            rmap[row, ids[s]] = indices[s]
        at += counts[r]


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
    cfg: np.ndarray,
    evaporation: float,
    radius: float,
    segments: np.ndarray,
    gate: np.ndarray,
    edges: np.ndarray,
    rays: np.ndarray,
    states: np.ndarray,
    transitions: np.ndarray,
    code: np.ndarray,
    rmap: np.ndarray,
    initial: np.ndarray,
    poses: np.ndarray,
    state: np.ndarray,
    fresh: np.ndarray,
    act_kind: np.ndarray,
    act_left: np.ndarray,
    fitness: np.ndarray,
    stored: np.ndarray,
    has_stored: np.ndarray,
    stored_now: np.ndarray,
    coll_snap: np.ndarray,
    gate_snap: np.ndarray,
    blocked_prev: np.ndarray,
    collisions: np.ndarray,
    gate_passes: np.ndarray,
    moving: np.ndarray,
    blocked_cycles: np.ndarray,
    snap_offset: np.ndarray,
    record: bool,
    rec_poses: np.ndarray,
    rec_sensors: np.ndarray,
    rec_states: np.ndarray,
) -> None:
    """Advance the swarm through cycles ``t_start .. t_end`` (inclusive, numbered from 1).

    Args:
        t_start, t_end: the block's first and last cycle.
        cfg: (CFG_SIZE,) int64 configuration (the CFG_* indices).
        evaporation: the divisor E.
        radius: the robots' body radius, mm.
        segments: (n, 4) float64 walls, mm.
        gate: (3,) float64 gate x, y_low, y_high in mm (ignored without CFG_HAS_GATE).
        edges, rays: the sensor direction tables of marbctl.world.sensors.sensor_tables.
        states, transitions, code: the pool of compiled states (marbctl.engine.compile).
        rmap: (robots, 256) int32 pool index of each robot's state id, -1 where it has none.
        initial: (robots,) int32 id of each q0, 0 for an empty automaton.
        poses: (robots, 3) float64 x mm, y mm, heading degrees; updated.
        state: (robots,) int32 current state id, 0 for none; updated.
        fresh: (robots,) bool, the next step counts as a change of state; updated.
        act_kind, act_left: (robots,) int64 running action (ACT_*) and its remaining budget.
        fitness: (robots,) float64.
        stored, has_stored: (robots,) float64 and bool, the Memory Genome's fitness.
        stored_now: (robots,) bool, set where a store happened (the caller clears it).
        coll_snap: (robots,) int64 collisions counted since the last snapshot.
        gate_snap: (robots,) bool, the gate was passed since the last snapshot.
        blocked_prev: (robots,) bool, the robot's last cycle had a blocked step.
        collisions, gate_passes, moving: (robots,) int64 cumulative counters.
        blocked_cycles: (robots,) int64 cumulative count of cycles with a blocked step, whatever
            the collision_count rule (the exploit guard's measure of pressing against obstacles).
        snap_offset: (robots,) int64 snapshot phase of each robot, 0..t_snap - 1 (cycles).
        record: fill the three recording arrays.
        rec_poses: (cycles + 1, robots, 3) poses after each cycle at row t - t_start + 1.
        rec_sensors: (cycles, robots, 7) readings of each cycle.
        rec_states: (cycles, robots) state id after each step, 0 for none.
    """
    n = poses.shape[0]
    t_snap = cfg[CFG_T_SNAP]
    t_evap = cfg[CFG_T_EVAP]
    every_step = cfg[CFG_EVERY_STEP] != 0
    counting = cfg[CFG_COLLISION]
    need_moved = cfg[CFG_MOVED] != 0
    slide = cfg[CFG_SLIDE] != 0
    int_fitness = cfg[CFG_INT] != 0
    move_state = cfg[CFG_MOVE_STATE] != 0
    gate_task = cfg[CFG_GATE_TASK] != 0
    use_rays = cfg[CFG_RAYS] != 0
    printed = cfg[CFG_PRINTED] != 0
    memory = cfg[CFG_MEMORY] != 0
    has_gate = cfg[CFG_HAS_GATE] != 0
    centre_only = cfg[CFG_CENTRE_ONLY] != 0
    memory_decay = cfg[CFG_MEMORY_DECAY] != 0
    # Farther than this (centre to centre, with a millimetre to spare) a robot is invisible.
    reach2 = (MAX_RANGE_MM + radius + 1.0) * (MAX_RANGE_MM + radius + 1.0)
    n_segments = segments.shape[0]
    gx = gate[0]

    ch = np.empty(n)
    sh = np.empty(n)
    sensors = np.zeros((n, SENSORS), dtype=np.int64)
    work = np.empty((8, 8))
    ray_work = np.empty((2, SENSORS * rays.shape[1]))
    stack = np.empty(max(code.shape[0], 1), dtype=np.int8)
    tried = np.zeros(n, dtype=np.bool_)
    moved = np.zeros(n, dtype=np.bool_)

    # cos/sin of each heading, recomputed only when a robot turns (the same expression as
    # heading_vectors, so the values are those of a fresh computation).
    heading_vectors(poses, ch, sh)
    # Readings depend on a robot's own pose and the positions of the robots within reach of it,
    # nothing else: a robot that kept its pose while every robot that moved stayed out of reach
    # (before and after its step) reads what it read the cycle before.
    own_change = np.ones(n, dtype=np.bool_)  # pose changed last cycle (all, at the start)
    movers = np.empty(n, dtype=np.int64)
    from_x = np.empty(n)
    from_y = np.empty(n)
    n_movers = 0
    for t in range(t_start, t_end + 1):
        for i in range(n):
            stale = own_change[i]
            if not stale:
                px = poses[i, 0]
                py = poses[i, 1]
                for m in range(n_movers):
                    j = movers[m]
                    ax = poses[j, 0] - px
                    ay = poses[j, 1] - py
                    bx = from_x[m] - px
                    by = from_y[m] - py
                    if ax * ax + ay * ay < reach2 or bx * bx + by * by < reach2:
                        stale = True
                        break
            if stale:
                sense_robot(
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
                    work,
                    ray_work,
                    sensors,
                )
        n_movers = 0
        for i in range(n):
            # The automaton step (sensing is done for everyone, so stepping and moving robot by
            # robot is the same as stepping all, then moving all).
            if initial[i] > 0:
                q = state[i]
                new = delta(states, transitions, code, rmap[i, q], initial[i], sensors, i, stack)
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

        for i in range(n):
            if (t + t_snap - snap_offset[i]) % t_snap == 0:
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
                if memory and fitness[i] > 0.0 and (not has_stored[i] or fitness[i] > stored[i]):
                    stored[i] = fitness[i]
                    has_stored[i] = True
                    stored_now[i] = True
        if t % t_evap == 0:
            for i in range(n):
                f = fitness[i] / evaporation
                if int_fitness:
                    f = float(np.trunc(f))
                fitness[i] = f
                if memory_decay and has_stored[i]:
                    f = stored[i] / evaporation
                    if int_fitness:
                        f = float(np.trunc(f))
                    stored[i] = f


def _drop_stale_cache() -> None:
    """Forget the kernel's cached machine code if the sensor model's source changed.

    numba validates a cached function against the file that defines it only, but the kernel
    inlines the sensor model of marbctl/world/sensors.py: after a change there, the cached
    kernel would still run the old sensors. A digest of that file, kept beside the cache, tells.
    """
    import contextlib
    import hashlib
    from pathlib import Path

    import marbctl.world.sensors as sensors_module

    digest = hashlib.sha256(Path(sensors_module.__file__).read_bytes()).hexdigest()
    functions: list[Any] = [run_cycles, load_maps, first_overlap, delta, evaluate]
    stamp = Path(functions[0]._cache.cache_path) / "kernel.sensors.sha256"
    with contextlib.suppress(OSError):
        if stamp.read_text() == digest:
            return
    for function in functions:
        function._cache.flush()
    with contextlib.suppress(OSError):  # a read-only installation: numba cannot cache there
        stamp.write_text(digest)


_drop_stale_cache()
