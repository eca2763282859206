"""The pymunk reference world: hand-made cases against docs/spec.md, and agreement with the kernel.

The hand-made cases run on both engines, so each engine is checked against the specification and
not only against the other. The agreement tests replay random swarms with random automata in the
kernel's rays mode and in pymunk and require the same readings, states and counters and the same
poses to 1e-9 mm, cycle by cycle.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from marbctl.engine.reference import ReferenceSettingError, ReferenceWorld, simulate_reference
from marbctl.engine.replay import simulate
from marbctl.engine.settings import Settings
from marbctl.engine.trajectory import Trajectory
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.model.mutation import mutate
from marbctl.world.field import Field, load_field
from marbctl.world.placement import initial_poses
from marbctl.world.sensors import sense

ENGINES = ["kernel", "pymunk"]
RAYS = Settings(sensor_mode="rays")
FIG2 = {
    "initial": 1,
    "states": [
        {"id": 1, "op": "Move", "par": 1, "transitions": [{"to": 2, "cond": "h2 >= 30"}]},
        {"id": 2, "op": "TurnRight", "par": 1, "transitions": [{"to": 1, "cond": "h2 < 30"}]},
    ],
}


def one_state(op: str, par: int) -> Automaton:
    """An automaton with a single state and no transitions: its action starts once."""
    return Automaton.from_json({"initial": 1, "states": [{"id": 1, "op": op, "par": par}]})


def program(steps: list[tuple[str, int, int]]) -> Automaton:
    """A timed sequence of actions: each (op, par, cycles) starts ``op`` and lets it run.

    Every state moves on with ``true``, so every step changes the state; Idle states in between
    keep the running action going (docs/spec.md §3). State 1 is an Idle entry, since a robot's first
    step already leaves q0; the last state, Idle, stays for good.
    """
    states: list[dict[str, Any]] = [{"id": 1, "op": "Idle", "par": 1}]
    for op, par, cycles in steps:
        states.append({"id": len(states) + 1, "op": op, "par": par})
        states += [{"id": len(states) + k + 1, "op": "Idle", "par": 1} for k in range(cycles - 1)]
    for state in states:
        state["transitions"] = [{"to": min(state["id"] + 1, len(states)), "cond": "true"}]
    return Automaton.from_json({"initial": 1, "states": states})


def run(
    field: Field | str,
    poses: list[tuple[float, float, float]] | np.ndarray,
    automata: list[Automaton],
    cycles: int,
    engine: str,
    **settings: Any,
) -> Trajectory:
    world = load_field(field) if isinstance(field, str) else field
    chosen = Settings(sensor_mode="rays", **settings)
    return simulate(world, np.asarray(poses, dtype=np.float64), automata, chosen, cycles, engine)


def d(x: float, a: float, b: float = 1.0) -> int:
    """docs/spec.md's d(x) with the product formula, written out once more for expected values."""
    return min(255, max(0, math.floor(255 * 51 ** ((13 - x * a * b) / 150))))


# Sensing.


@pytest.mark.parametrize("rays", [9, 64])
def test_a_single_robot_reads_the_documented_example(rays: int) -> None:
    world = ReferenceWorld(
        load_field("empty"),
        np.array([[100.0, 490.0, 0.0]]),
        Settings(sensor_mode="rays", sensor_rays=rays),
    )
    assert world.sense(0) == (0, 0, 0, 17, 26, 17, 0)


def test_a_robot_ahead_is_seen_with_the_robot_reflectivity() -> None:
    poses = np.array([[500.0, 490.0, 0.0], [560.0, 490.0, 180.0]])
    world = ReferenceWorld(load_field("empty"), poses, RAYS)
    # The centres are 60 mm apart: the nearest point of the other disc is 47 mm away, a = 2.
    reading = d(47.0, 2.0)
    assert world.sense(0) == (d(47.0, 2.0, 0.75), reading, 0, 0, 0, 0, 0)
    assert world.sense(1)[:2] == (d(47.0, 2.0, 0.75), reading)
    assert world.nearest(0)[1] == pytest.approx((47.0, 2.0), abs=1e-9)


def test_the_printed_formula_is_selectable() -> None:
    world = ReferenceWorld(
        load_field("empty"),
        np.array([[100.0, 490.0, 0.0]]),
        Settings(sensor_mode="rays", sensor_formula="printed"),
    )
    behind = math.floor(255 * 51 ** ((13 - (100 - 1)) / 150))
    assert world.sense(0)[4] == behind


def test_centre_only_robot_sensing_is_refused() -> None:
    # A replay switches to rays with model_copy, which does not validate the combination.
    settings = Settings(robot_sensing="centre").model_copy(update={"sensor_mode": "rays"})
    with pytest.raises(ReferenceSettingError, match="robot_sensing"):
        simulate_reference(
            load_field("empty"), np.array([[100.0, 490.0, 0.0]]), [EMPTY], settings, 1
        )


def test_the_exact_cones_are_refused() -> None:
    with pytest.raises(ReferenceSettingError, match="sensor_mode"):
        simulate_reference(
            load_field("empty"), np.array([[100.0, 490.0, 0.0]]), [EMPTY], Settings(), 1
        )


@pytest.mark.parametrize(
    ("poses", "automata", "cycles", "message"),
    [
        (np.zeros((2, 2)), [EMPTY, EMPTY], 1, "poses: expected shape"),
        (np.array([[100.0, 490.0, 0.0]]), [EMPTY, EMPTY], 1, "one automaton per robot"),
        (np.array([[100.0, 490.0, 0.0]]), [EMPTY], -1, "cycles"),
    ],
)
def test_bad_arguments_are_refused(
    poses: np.ndarray, automata: list[Automaton], cycles: int, message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        simulate_reference(load_field("empty"), poses, automata, RAYS, cycles)


def test_dense_rays_approach_the_exact_cones_from_below() -> None:
    # A fan of rays sees part of each cone, so its nearest hit is never nearer than the cone's
    # closest point and its reading is at most the exact one (unless a wall lies just behind the
    # rim of the robot the cone sees: sparse fans show that, 64 rays on these layouts do not).
    # Without exposed wall ends (the empty field) 64 rays meet the exact readings within the
    # rounding of d(x); the ends of the gate and boxes can slip between rays, so there only the
    # mean gap must shrink as rays are added.
    rng = np.random.default_rng(11)
    for name in ["empty", "gate", "complex"]:
        field = load_field(name)
        gaps: dict[int, list[np.ndarray]] = {9: [], 64: []}
        for _ in range(4):
            poses = initial_poses(field, 26, rng)
            exact = np.array(sense(field, poses, Settings(sensor_mode="cone")))
            for rays in gaps:
                world = ReferenceWorld(field, poses, Settings(sensor_mode="rays", sensor_rays=rays))
                fan = np.array([world.sense(i) for i in range(26)])
                gaps[rays].append(exact - fan)
        dense = np.concatenate(gaps[64])
        assert dense.min() >= 0, name
        if name == "empty":
            assert dense.max() <= 1
        assert np.abs(dense).mean() < np.abs(np.concatenate(gaps[9])).mean(), name


# Motion, collisions, gate: each engine against docs/spec.md.


@pytest.mark.parametrize("engine", ENGINES)
def test_driving_into_a_wall_is_blocked_and_every_blocked_cycle_counts(engine: str) -> None:
    # (Move, 255) towards the left wall from x = 30: four free steps to x = 14, then every step
    # of the remaining budget (255 mm = 63 steps of 4 and one of 3) is blocked.
    out = run("empty", [(30.0, 490.0, 180.0)], [one_state("Move", 255)], 100, engine)
    assert out.poses[4:, 0, 0] == pytest.approx(np.full(97, 14.0), abs=1e-9)
    assert out.poses[:, 0, 1] == pytest.approx(np.full(101, 490.0), abs=1e-9)
    assert out.collisions.tolist() == [60]
    assert out.moving_cycles.tolist() == [4]
    # Snapshot 50: the Move was tried, 46 collisions; snapshot 100: the action is over, 14 more.
    assert out.fitness.tolist() == [(1 - 3 * 46) + (0 - 3 * 14)]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(("arithmetic", "expected"), [("int", -68 - 42), ("float", -68.5 - 42)])
def test_evaporation_truncates_toward_zero(engine: str, arithmetic: str, expected: float) -> None:
    # As above, with evaporation at cycle 60: -137 / 2 is -68 in integers, -68.5 in reals.
    out = run(
        "empty",
        [(30.0, 490.0, 180.0)],
        [one_state("Move", 255)],
        100,
        engine,
        t_evap=60,
        fitness_arithmetic=arithmetic,
    )
    assert out.fitness.tolist() == [expected]


@pytest.mark.parametrize("engine", ENGINES)
def test_touching_is_not_overlapping(engine: str) -> None:
    # From x = 29 the fourth step ends exactly at contact with the left wall (centre 13 mm from
    # it), which is allowed; the next steps would overlap. Likewise a robot may stop exactly
    # 26 mm from another's centre.
    wall = run("empty", [(29.0, 490.0, 180.0)], [one_state("Move", 40)], 12, engine)
    assert wall.poses[-1, 0, 0] == 13.0
    assert wall.collisions.tolist() == [6]
    robot = run(
        "empty",
        [(500.0, 490.0, 0.0), (530.0, 490.0, 0.0)],
        [one_state("Move", 8), EMPTY],
        3,
        engine,
    )
    assert robot.poses[-1, 0, 0] == 504.0
    assert robot.collisions.tolist() == [1, 0]


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize(
    ("counting", "restart", "expected"),
    [
        ("blocked_cycle", "every_step", 96),  # the action restarts, so all 96 are blocked
        ("contact", "on_change", 1),  # one contact: blocked from cycle 5 on
        ("snapshot", "on_change", 2),  # at most one in cycles 1-50 and one in 51-100
        ("snapshot", "every_step", 2),
    ],
)
def test_collision_counting_variants(
    engine: str, counting: str, restart: str, expected: int
) -> None:
    out = run(
        "empty",
        [(30.0, 490.0, 180.0)],
        [one_state("Move", 255)],
        100,
        engine,
        collision_count=counting,
        action_restart=restart,
    )
    assert out.collisions.tolist() == [expected]


@pytest.mark.parametrize("engine", ENGINES)
def test_robots_move_in_index_order(engine: str) -> None:
    # Two robots in a row 27 mm apart, both driving +x. Robot 0 leads in the first layout and
    # moves first, so robot 1 follows freely; in the second, robot 0 trails and runs into robot 1
    # before robot 1 has moved away: one collision, then the gap is 31 mm.
    move = one_state("Move", 40)
    leading = run("empty", [(500.0, 490.0, 0.0), (473.0, 490.0, 0.0)], [move, move], 12, engine)
    assert leading.collisions.tolist() == [0, 0]
    trailing = run("empty", [(473.0, 490.0, 0.0), (500.0, 490.0, 0.0)], [move, move], 12, engine)
    assert trailing.collisions.tolist() == [1, 0]
    assert trailing.poses[-1, :, 0] == pytest.approx([509.0, 540.0], abs=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
def test_sliding_along_a_wall(engine: str) -> None:
    # Heading 150 degrees into the left wall: blocked steps slide up along it by the step's
    # y component (4 sin 150° = 2 mm), and each of them is still a collision.
    block = run("empty", [(30.0, 490.0, 150.0)], [one_state("Move", 200)], 30, engine)
    slide = run(
        "empty", [(30.0, 490.0, 150.0)], [one_state("Move", 200)], 30, engine, contact="slide"
    )
    assert block.poses[-1, 0, 1] == pytest.approx(block.poses[5, 0, 1], abs=1e-9)
    x = slide.poses[:, 0, 0]
    assert x.min() >= 13.0
    assert slide.collisions[0] > 20
    assert slide.collisions[0] == block.collisions[0]
    assert slide.moving_cycles[0] == 30
    assert slide.poses[-1, 0, 1] == pytest.approx(490.0 + 2.0 * 30, abs=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("task", ["collision_avoidance", "gate_passing"])
def test_a_gate_pass_is_counted_once(engine: str, task: str) -> None:
    # Straight through the opening from x = 701.5 to 951.5: one crossing of x = 720 at cycle 5.
    out = run("gate", [(701.5, 480.0, 0.0)], [one_state("Move", 250)], 100, engine, task=task)
    assert out.gate_passes.tolist() == [1]
    assert out.collisions.tolist() == [0]
    crossed = np.flatnonzero(np.diff(out.poses[:, 0, 0] < 720.0))
    assert crossed.tolist() == [4]
    bonus = 10 if task == "gate_passing" else 0
    assert out.fitness.tolist() == [1 + bonus]


@pytest.mark.parametrize("engine", ENGINES)
def test_a_return_through_the_gate_is_a_second_pass(engine: str) -> None:
    # Through the opening (crossing in cycle 5), turn around in place, and back (cycle 34).
    shuttle = program([("Move", 40, 10), ("TurnLeft", 180, 18), ("Move", 40, 10)])
    out = run("gate", [(701.5, 480.0, 0.0)], [shuttle], 50, engine)
    assert out.gate_passes.tolist() == [2]
    crossed = np.flatnonzero(np.diff(out.poses[:, 0, 0] < 720.0))
    assert crossed.tolist() == [4, 33]
    assert out.poses[-1, 0] == pytest.approx([701.5, 480.0, 180.0], abs=1e-9)


@pytest.mark.parametrize("engine", ENGINES)
def test_turning_wraps_the_heading_and_never_collides(engine: str) -> None:
    left = run("empty", [(14.0, 14.0, 355.0)], [one_state("TurnLeft", 25)], 4, engine)
    assert left.poses[:, 0, 2] == pytest.approx([355.0, 5.0, 15.0, 20.0, 20.0], abs=1e-9)
    right = run("empty", [(14.0, 14.0, 5.0)], [one_state("TurnRight", 25)], 4, engine)
    assert right.poses[:, 0, 2] == pytest.approx([5.0, 355.0, 345.0, 340.0, 340.0], abs=1e-9)
    assert left.collisions.tolist() == right.collisions.tolist() == [0]
    assert left.moving_cycles.tolist() == [0]


@pytest.mark.parametrize("engine", ENGINES)
def test_the_fig2_avoider_records_states_and_stop_ends_an_action(engine: str) -> None:
    poses = [(200.0, 490.0, 0.0), (600.0, 300.0, 90.0), (700.0, 700.0, 0.0)]
    stopper = Automaton.from_json(
        {
            "initial": 10,
            "states": [
                {"id": 10, "op": "Idle", "par": 1, "transitions": [{"to": 1, "cond": "true"}]},
                {"id": 1, "op": "Move", "par": 100, "transitions": [{"to": 2, "cond": "true"}]},
                {"id": 2, "op": "Idle", "par": 1, "transitions": [{"to": 3, "cond": "true"}]},
                {"id": 3, "op": "Stop", "par": 1, "transitions": [{"to": 3, "cond": "true"}]},
            ],
        }
    )
    out = run("empty", poses, [Automaton.from_json(FIG2), stopper, EMPTY], 20, engine)
    # Nothing ahead: the avoider stays in state 1, so (Move, 1) starts once: 1 mm in all.
    assert out.states[:, 0].tolist() == [1] * 20
    assert out.poses[-1, 0, 0] == pytest.approx(201.0, abs=1e-9)
    # Move starts in state 1, Idle keeps it for one more cycle, Stop ends it: 2 steps of 4 mm.
    assert out.states[:3, 1].tolist() == [1, 2, 3]
    assert out.poses[-1, 1, 1] == pytest.approx(308.0, abs=1e-9)
    # The empty automaton has no state and never moves.
    assert out.states[:, 2].tolist() == [0] * 20
    assert out.poses[-1, 2].tolist() == [700.0, 700.0, 0.0]


# Agreement of the two engines.

OPS = ["Move", "Move", "Move", "Move", "TurnLeft", "TurnRight", "Stop", "Idle"]
RELATIONS = ["<", ">", "<=", ">=", "=", "!=", "~", "!~"]


def random_condition(rng: np.random.Generator, depth: int = 0) -> str:
    """Conditions that switch in a swarm: sensors against thresholds where readings lie."""
    roll = rng.random()
    if depth < 2 and roll < 0.25:
        joint = "AND" if rng.random() < 0.5 else "OR"
        left, right = random_condition(rng, depth + 1), random_condition(rng, depth + 1)
        return f"({left} {joint} {right})"
    if roll < 0.32:
        return "true" if rng.random() < 0.5 else "false"
    h = f"h{rng.integers(1, 8)}"
    z = f"h{rng.integers(1, 8)}" if rng.random() < 0.2 else str(int(rng.integers(1, 120)))
    return f"{h} {RELATIONS[rng.integers(len(RELATIONS))]} {z}"


def random_automaton(rng: np.random.Generator) -> Automaton:
    """1-5 states, mostly Move, up to four transitions each.

    Most states end their list with ``true`` to another state, so the swarm keeps changing state
    and starting actions (under ``on_change`` a robot that stays in its state stands still).
    """
    ids = [int(i) for i in rng.choice(np.arange(1, 40), size=rng.integers(1, 6), replace=False)]
    states = []
    for sid in ids:
        op = OPS[rng.integers(len(OPS))]
        par = int(rng.integers(1, 120 if op == "Move" else 100))
        transitions = [
            {"to": int(rng.choice(ids)), "cond": random_condition(rng)}
            for _ in range(rng.integers(0, 4))
        ]
        if rng.random() < 0.7:
            transitions.append({"to": int(rng.choice(ids)), "cond": "true"})
        states.append({"id": sid, "op": op, "par": par, "transitions": transitions})
    return Automaton.from_json({"initial": int(rng.choice(ids)), "states": states})


def mutated_automaton(rng: np.random.Generator, steps: int) -> Automaton:
    automaton = EMPTY
    for _ in range(steps):
        automaton, _, _ = mutate(automaton, rng)
    return automaton


def assert_same(kernel: Trajectory, reference: Trajectory) -> None:
    for cycle in range(kernel.sensors.shape[0]):
        # The first diverging cycle says more than a whole-array diff.
        np.testing.assert_array_equal(
            kernel.sensors[cycle],
            reference.sensors[cycle],
            err_msg=f"readings of cycle {cycle + 1}",
        )
        np.testing.assert_array_equal(
            kernel.states[cycle], reference.states[cycle], err_msg=f"states of cycle {cycle + 1}"
        )
        np.testing.assert_allclose(
            kernel.poses[cycle + 1],
            reference.poses[cycle + 1],
            rtol=0,
            atol=1e-9,
            err_msg=f"poses after cycle {cycle + 1}",
        )
    np.testing.assert_array_equal(kernel.collisions, reference.collisions)
    np.testing.assert_array_equal(kernel.gate_passes, reference.gate_passes)
    np.testing.assert_array_equal(kernel.moving_cycles, reference.moving_cycles)
    np.testing.assert_array_equal(kernel.blocked_cycles, reference.blocked_cycles)
    np.testing.assert_array_equal(kernel.fitness, reference.fitness)


def both(
    field: Field, poses: np.ndarray, automata: list[Automaton], settings: Settings, cycles: int
) -> Trajectory:
    kernel = simulate(field, poses, automata, settings, cycles, engine="kernel")
    reference = simulate(field, poses, automata, settings, cycles, engine="pymunk")
    assert_same(kernel, reference)
    return reference


VARIANTS = {
    "defaults": {},
    "every_step_contact_slide": {
        "action_restart": "every_step",
        "collision_count": "contact",
        "contact": "slide",
    },
    "state_moved_float_printed": {
        "move_op": "state",
        "move_credit": "moved",
        "fitness_arithmetic": "float",
        "sensor_formula": "printed",
        "collision_count": "snapshot",
        "task": "gate_passing",
    },
    "large_body_slide": {"body_radius": 18.38, "contact": "slide", "collision_count": "contact"},
}


@pytest.mark.parametrize("name", ["empty", "gate", "complex"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_the_engines_agree_on_random_swarms(name: str, variant: str) -> None:
    rng = np.random.default_rng([7, len(name), len(variant)])
    field = load_field(name)
    settings = Settings(sensor_mode="rays", t_snap=20, t_evap=70, **VARIANTS[variant])
    poses = initial_poses(field, 16, rng, radius=settings.body_radius)
    automata = [random_automaton(rng) for _ in range(16)]
    out = both(field, poses, automata, settings, 200)
    # Not a vacuous agreement: the swarm moved, met obstacles and scored.
    assert out.moving_cycles.sum() > 200
    assert out.collisions.sum() > 0
    assert np.any(out.fitness != 0)


def test_the_engines_agree_on_mutated_genomes() -> None:
    rng = np.random.default_rng(2009)
    field = load_field("gate")
    poses = initial_poses(field, 26, rng)
    automata = [mutated_automaton(rng, int(rng.integers(50, 600))) for _ in range(26)]
    out = both(field, poses, automata, Settings(sensor_mode="rays", t_snap=25), 300)
    assert out.moving_cycles.sum() > 0


def test_the_engines_agree_at_the_gate() -> None:
    # A crowd around the opening, driving mostly along x: crossings, jams at the gate's ends.
    rng = np.random.default_rng(3)
    field = load_field("gate")
    poses = np.array(
        [
            (x, y, h)
            for x, y, h in zip(
                np.repeat([640.0, 680.0, 760.0, 800.0], 5),
                np.tile([420.0, 450.0, 490.0, 530.0, 560.0], 4),
                rng.choice([0.0, 180.0, 10.0, 170.0, 350.0], 20),
                strict=True,
            )
        ]
    )
    automata = [random_automaton(rng) for _ in range(20)]
    out = both(
        field,
        poses,
        automata,
        Settings(sensor_mode="rays", task="gate_passing", t_snap=10, t_evap=60),
        300,
    )
    assert out.gate_passes.sum() >= 3
    assert out.collisions.sum() > 0


@hsettings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    name=st.sampled_from(["empty", "gate", "complex"]),
    robots=st.integers(2, 26),
    rays=st.sampled_from([2, 5, 9]),
    restart=st.sampled_from(["on_change", "every_step"]),
    counting=st.sampled_from(["blocked_cycle", "contact", "snapshot"]),
    credit=st.sampled_from(["tried", "moved"]),
    contact=st.sampled_from(["block", "slide"]),
    arithmetic=st.sampled_from(["int", "float"]),
    move_op=st.sampled_from(["action", "state"]),
    formula=st.sampled_from(["product", "printed"]),
    task=st.sampled_from(["collision_avoidance", "gate_passing"]),
)
def test_the_engines_agree_under_any_settings(
    seed: int,
    name: str,
    robots: int,
    rays: int,
    restart: str,
    counting: str,
    credit: str,
    contact: str,
    arithmetic: str,
    move_op: str,
    formula: str,
    task: str,
) -> None:
    rng = np.random.default_rng(seed)
    field = load_field(name)
    settings = Settings(
        sensor_mode="rays",
        sensor_rays=rays,
        action_restart=restart,
        collision_count=counting,
        move_credit=credit,
        contact=contact,
        fitness_arithmetic=arithmetic,
        move_op=move_op,
        sensor_formula=formula,
        task=task,
        t_snap=int(rng.integers(1, 40)),
        t_evap=int(rng.integers(1, 120)),
        evaporation=float(rng.choice([1.5, 2.0, 3.0])),
    )
    poses = initial_poses(field, robots, rng)
    automata = [random_automaton(rng) for _ in range(robots)]
    both(field, poses, automata, settings, 150)
