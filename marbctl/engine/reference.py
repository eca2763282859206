"""The pymunk reference world: a replay of docs/spec.md §3-§4 in a rigid-body library.

An independent implementation of a replay, written to be evidently right rather than fast: walls
are static pymunk segments, each robot a kinematic body with a 13 mm circle, a sensor's distance
is the nearest first hit of Chipmunk's segment query (what ``Space.segment_query_first`` wraps)
along its rays, a motion step is blocked when ``Space.shape_query`` finds a probe circle at the
candidate centre overlapping a wall or another robot, and the automata run through their own
Python ``Automaton.step``. What the two engines
share is only the definition of what is measured (docs/model.md, "The engine"): the ray offsets
and ray length of :mod:`marbctl.world.sensors`, the order of floating-point operations that turns
a heading into directions, and the constants of docs/spec.md. Intersections, overlaps, the automaton
step and the bookkeeping of the cycle are computed here again, so a disagreement with the kernel
in its ``rays`` mode points at a bug on one side.

The reference always senses along rays; the kernel's exact cones are checked against it with many
rays instead (a fan of rays sees part of each cone, so it never finds anything nearer than the
cone does, and with enough rays it finds the same).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pymunk

from marbctl.engine.settings import Settings
from marbctl.engine.trajectory import Trajectory
from marbctl.errors import MarbctlError
from marbctl.model.automaton import Automaton, Command
from marbctl.world.field import Field, Gate
from marbctl.world.sensors import (
    A_ROBOT,
    A_WALL,
    CONE_B,
    DEG,
    MAX_RANGE_MM,
    SENSOR_OFFSET_MM,
    ray_angles,
)

#: Per-cycle motion: 4 mm forward, 10 degrees of turn (docs/spec.md §3).
MOVE_STEP_MM = 4
TURN_STEP_DEG = 10
#: Fitness snapshot terms (docs/spec.md §4).
COLLISION_PENALTY = 3
GATE_REWARD = 10

# A running action is (kind, budget left); plain ints keep the cycle loop free of enum lookups.
_NONE, _MOVE, _LEFT, _RIGHT = range(4)
_ACTIONS = {Command.Move: _MOVE, Command.TurnLeft: _LEFT, Command.TurnRight: _RIGHT}
_MISS = (math.inf, A_WALL)


class ReferenceSettingError(MarbctlError, ValueError):
    """A setting the pymunk reference world does not implement."""


def sensor_value(x: float, a: float, b: float, printed: bool) -> int:
    """d(x) of docs/spec.md §3, clamped to 0..255; 0 for nothing seen (``x`` = inf) or out of range.

    Args:
        x: distance from the robot's centre to the closest object, mm.
        a: 1 for a wall, 2 for a robot.
        b: 0.75 for sensor 1, 1 for sensors 2..7.
        printed: the paper's printed ``x - a·b`` instead of the product ``x·a·b``.
    """
    if not x < MAX_RANGE_MM:
        return 0
    if printed:
        e = (SENSOR_OFFSET_MM - (x - a * b)) / 150.0
    else:
        e = (SENSOR_OFFSET_MM - x * a * b) / 150.0
    return min(255, max(0, math.floor(255.0 * math.pow(51.0, e))))


class ReferenceWorld:
    """A swarm's bodies in a pymunk space: sensing along rays and blocked motion.

    The space is never stepped: robots are kinematic bodies placed by hand, and pymunk serves
    only its queries. Each robot's circle carries its own shape-filter group, and every query made
    for robot ``i`` uses that group, so a robot neither sees nor collides with itself.

    Args:
        field: the walls.
        poses: (robots, 3) start poses: x mm, y mm, heading degrees.
        settings: ``sensor_rays``, ``sensor_formula`` and ``body_radius``.
    """

    def __init__(self, field: Field, poses: np.ndarray, settings: Settings) -> None:
        self.space = pymunk.Space()
        self._order: dict[pymunk.Shape, int] = {}
        n_walls = len(field.segments)
        for k, (x1, y1, x2, y2) in enumerate(field.segments.tolist()):
            wall = pymunk.Segment(self.space.static_body, (x1, y1), (x2, y2), 0.0)
            self.space.add(wall)
            self._order[wall] = k
        self.x = [float(v) for v in poses[:, 0]]
        self.y = [float(v) for v in poses[:, 1]]
        self.heading = [float(v) for v in poses[:, 2]]
        self.bodies: list[pymunk.Body] = []
        self.filters: list[pymunk.ShapeFilter] = []
        discs: list[pymunk.Circle] = []
        for i in range(len(self.x)):
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = (self.x[i], self.y[i])
            disc = pymunk.Circle(body, settings.body_radius)
            group = pymunk.ShapeFilter(group=i + 1)
            disc.filter = group
            self.space.add(body, disc)
            self.bodies.append(body)
            self.filters.append(group)
            self._order[disc] = n_walls + i  # walls first, then robots by index (docs/model.md)
            discs.append(disc)
        # The candidate position of a motion step is tried with a probe that is not in the space.
        self._probe_body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        self._probe = pymunk.Circle(self._probe_body, settings.body_radius)

        # A ray shared by two cones (sensor 1 lies inside sensor 2) is cast once per sensing.
        offsets = ray_angles(settings)
        unique: dict[float, int] = {}
        self._cone_rays: list[list[int]] = []
        for row in offsets.tolist():
            self._cone_rays.append([unique.setdefault(o, len(unique)) for o in row])
        self._rays = [(math.cos(o * DEG), math.sin(o * DEG)) for o in unique]
        self._hits = [_MISS] * len(self._rays)
        self._robot_shapes = set(discs)
        self._printed = settings.sensor_formula == "printed"
        self._b = [float(b) for b in CONE_B]

    def nearest(self, i: int) -> list[tuple[float, float]]:
        """What each of robot ``i``'s seven sensors sees: (distance mm, a) of the nearest hit.

        Each ray runs MAX_RANGE_MM from the robot's centre; a cone's distance is its rays' nearest
        hit, and what was hit decides ``a`` (1 wall, 2 robot; a wall wins a tie, as walls are
        examined first in docs/model.md). Nothing hit: (inf, 1).
        """
        x, y = self.x[i], self.y[i]
        h = self.heading[i] * DEG
        ch, sh = math.cos(h), math.sin(h)
        query = self.space.segment_query_first
        robots = self._robot_shapes
        group = self.filters[i]
        length = MAX_RANGE_MM
        hits = self._hits
        start = (x, y)
        for r, (co, so) in enumerate(self._rays):
            # The direction as docs/model.md composes it: the heading vector rotated by the offset.
            ux = ch * co - sh * so
            uy = sh * co + ch * so
            info = query(start, (x + length * ux, y + length * uy), 0.0, group)
            if info is None:
                hits[r] = _MISS
            else:
                hits[r] = (info.alpha * length, A_ROBOT if info.shape in robots else A_WALL)
        return [min([hits[r] for r in rays]) for rays in self._cone_rays]

    def sense(self, i: int) -> tuple[int, ...]:
        """The readings h1..h7 of robot ``i`` in the current world (d(x) of :meth:`nearest`)."""
        printed = self._printed
        seen = self.nearest(i)
        return tuple(
            sensor_value(x, a, b, printed) for (x, a), b in zip(seen, self._b, strict=True)
        )

    def overlap(self, i: int, x: float, y: float) -> pymunk.Shape | None:
        """The first wall or robot (walls in field order, then robots) robot ``i`` would overlap
        with its centre at (x, y), or None where the place is free."""
        self._probe_body.position = (x, y)
        self._probe.filter = self.filters[i]
        found = self.space.shape_query(self._probe)
        if not found:
            return None
        return min((q.shape for q in found), key=self._order.__getitem__)

    def place(self, i: int, x: float, y: float) -> None:
        """Move robot ``i``'s centre to (x, y) mm and update pymunk's spatial index."""
        self.x[i] = x
        self.y[i] = y
        self.bodies[i].position = (x, y)
        self.space.reindex_shapes_for_body(self.bodies[i])

    def poses(self) -> np.ndarray:
        """The current poses, (robots, 3): x mm, y mm, heading degrees."""
        return np.column_stack((self.x, self.y, self.heading))


def simulate_reference(
    field: Field,
    poses: np.ndarray,
    automata: Sequence[Automaton],
    settings: Settings,
    cycles: int,
) -> Trajectory:
    """Replay a swarm with fixed automata in the pymunk world.

    docs/spec.md's control loop (§3) with its fitness snapshots and evaporation (§4), without genome
    events, cycle by cycle as docs/model.md ("The engine") states it: all robots read their
    sensors, then each in index order makes one automaton step, starts an action where its state
    changed (at every step under ``action_restart = "every_step"``) and executes one cycle of its
    running action; a blocked Move step is a collision; snapshots and evaporation follow motion.

    Args:
        field: the world's walls and gate.
        poses: (robots, 3) start poses: x mm, y mm, heading degrees in [0, 360).
        automata: one automaton per robot, stepped with its own ``step``.
        settings: the run's settings. Those that shape a replay are honoured (``sensor_formula``,
            ``sensor_rays``, ``action_restart``, ``collision_count``, ``move_credit``,
            ``contact``, ``fitness_arithmetic``, ``move_op``, ``task``, ``t_snap``,
            ``snapshot_phase``, ``t_evap``, ``evaporation``, ``body_radius``); ``sensor_mode``
            must be ``"rays"`` (so ``robot_sensing`` is ``"body"``).
        cycles: the number of cycles to simulate.

    Returns:
        The trajectory: poses before the first and after every cycle, each cycle's readings and
        states, and the final fitness and counters.

    Raises:
        ReferenceSettingError: ``sensor_mode`` is not ``"rays"``.
        ValueError: ``poses`` is not (robots, 3), there is not one automaton per robot, or
            ``cycles`` is negative.
    """
    if settings.sensor_mode != "rays":
        raise ReferenceSettingError(
            "sensor_mode: the pymunk reference senses along rays only, expected 'rays', got "
            f"{settings.sensor_mode!r}"
        )
    if settings.robot_sensing != "body":
        raise ReferenceSettingError(
            "robot_sensing: a ray hits a robot's disc wherever it lies, expected 'body', got "
            f"{settings.robot_sensing!r}"
        )
    start = np.asarray(poses, dtype=np.float64)
    if start.ndim != 2 or start.shape[1] != 3:
        raise ValueError(f"poses: expected shape (robots, 3), got {start.shape}")
    n = start.shape[0]
    if len(automata) != n:
        raise ValueError(f"automata: expected one automaton per robot ({n}), got {len(automata)}")
    if cycles < 0:
        raise ValueError(f"cycles: expected a number of cycles >= 0, got {cycles}")

    world = ReferenceWorld(field, start, settings)
    every_step = settings.action_restart == "every_step"
    counting = settings.collision_count
    need_moved = settings.move_credit == "moved"
    slide = settings.contact == "slide"
    int_fitness = settings.fitness_arithmetic == "int"
    offsets = settings.snapshot_offsets(n)
    move_state = settings.move_op == "state"
    gate = field.gate
    gate_task = settings.task == "gate_passing"
    labels = [{s.id: (s.op, s.par) for s in a.states} for a in automata]

    state: list[int | None] = [None] * n
    kind = [_NONE] * n
    left = [0] * n
    fitness = [0.0] * n
    coll_snap = [0] * n
    gate_snap = [False] * n
    blocked_prev = [False] * n
    tried = [False] * n
    moved = [False] * n
    collisions = [0] * n
    gate_passes = [0] * n
    moving = [0] * n
    blocked_cycles = [0] * n

    out_poses = np.empty((cycles + 1, n, 3), dtype=np.float64)
    out_sensors = np.empty((cycles, n, 7), dtype=np.uint8)
    out_states = np.empty((cycles, n), dtype=np.int32)
    out_poses[0] = start
    for t in range(1, cycles + 1):
        readings = [world.sense(i) for i in range(n)]
        for i in range(n):
            automaton = automata[i]
            if automaton.initial is not None:
                q = state[i]
                # A robot without a state yet steps from q0; that first step is a change.
                new = automaton.step(automaton.initial if q is None else q, readings[i])
                assert new is not None
                state[i] = new
                if new != q or every_step:
                    op, par = labels[i][new]
                    if op in _ACTIONS:
                        kind[i] = _ACTIONS[op]
                        left[i] = par
                    elif op == Command.Stop:
                        kind[i] = _NONE
                        left[i] = 0
            tried[i], moved[i], blocked = _act(world, i, kind, left, slide)
            if moved[i]:
                moving[i] += 1
                if gate is not None and _passes(gate, world, i, out_poses[t - 1, i]):
                    gate_passes[i] += 1
                    gate_snap[i] = True
            if blocked:
                blocked_cycles[i] += 1
            if blocked and (
                counting == "blocked_cycle"
                or (counting == "contact" and not blocked_prev[i])
                or (counting == "snapshot" and coll_snap[i] == 0)
            ):
                collisions[i] += 1
                coll_snap[i] += 1
            blocked_prev[i] = blocked
        out_sensors[t - 1] = readings
        out_states[t - 1] = [0 if q is None else q for q in state]
        out_poses[t] = world.poses()

        for i in range(n):
            if (t - offsets[i]) % settings.t_snap == 0:
                if move_state:
                    q = state[i]
                    credit = q is not None and labels[i][q][0] == Command.Move
                else:
                    credit = tried[i]
                if need_moved:
                    credit = credit and moved[i]
                snap = int(credit) - COLLISION_PENALTY * coll_snap[i]
                if gate_task and gate_snap[i]:
                    snap += GATE_REWARD
                fitness[i] += snap
                coll_snap[i] = 0
                gate_snap[i] = False
        if t % settings.t_evap == 0:
            for i in range(n):
                f = fitness[i] / settings.evaporation
                fitness[i] = float(math.trunc(f)) if int_fitness else f

    return Trajectory(
        poses=out_poses,
        sensors=out_sensors,
        states=out_states,
        fitness=np.array(fitness, dtype=np.float64),
        collisions=np.array(collisions, dtype=np.int64),
        gate_passes=np.array(gate_passes, dtype=np.int64),
        moving_cycles=np.array(moving, dtype=np.int64),
        blocked_cycles=np.array(blocked_cycles, dtype=np.int64),
    )


def _act(
    world: ReferenceWorld, i: int, kind: list[int], left: list[int], slide: bool
) -> tuple[bool, bool, bool]:
    """One cycle of robot ``i``'s running action.

    Returns:
        (tried, moved, blocked): a Move step was tried, the centre changed, the step was blocked.
    """
    k = kind[i]
    if k == _NONE:
        return False, False, False
    if k != _MOVE:
        s = min(TURN_STEP_DEG, left[i])
        left[i] -= s
        if left[i] == 0:
            kind[i] = _NONE
        h = world.heading[i]
        # One step is at most 10 degrees, so one wrap keeps the heading in [0, 360).
        if k == _LEFT:
            h += s
            if h >= 360.0:
                h -= 360.0
        else:
            h -= s
            if h < 0.0:
                h += 360.0
        world.heading[i] = h
        return False, False, False

    s = min(MOVE_STEP_MM, left[i])
    left[i] -= s  # a blocked step uses up its budget as if driven (docs/spec.md §3)
    if left[i] == 0:
        kind[i] = _NONE
    x, y = world.x[i], world.y[i]
    h = world.heading[i] * DEG
    mx = s * math.cos(h)
    my = s * math.sin(h)
    nx, ny = x + mx, y + my
    obstacle = world.overlap(i, nx, ny)
    if obstacle is None:
        world.place(i, nx, ny)
        return True, True, False
    if slide:
        # Slide along the obstacle: drop the step's component into it (the obstacle's normal at
        # the point closest to the old centre), if the step pushes into it and the rest is free.
        normal = obstacle.point_query((x, y)).gradient
        md = mx * normal.x + my * normal.y
        if md < 0.0:
            nx = x + (mx - md * normal.x)
            ny = y + (my - md * normal.y)
            if world.overlap(i, nx, ny) is None and (nx != x or ny != y):
                world.place(i, nx, ny)
                return True, True, True
    return True, False, True


def _passes(gate: Gate, world: ReferenceWorld, i: int, before: np.ndarray) -> bool:
    """Did robot ``i``'s last step, from pose ``before``, cross the gate line inside the opening."""
    gx = gate.x
    x0, y0 = float(before[0]), float(before[1])
    x1, y1 = world.x[i], world.y[i]
    if (x0 < gx) == (x1 < gx):
        return False
    yc = y0 + (y1 - y0) * (gx - x0) / (x1 - x0)
    return gate.y_low < yc < gate.y_high
