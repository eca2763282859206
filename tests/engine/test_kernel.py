"""The compiled kernel: the automaton step against Automaton.step, and the cycle's mechanics."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import typeof

from marbctl.engine import kernel
from marbctl.engine.arena import Arena
from marbctl.engine.genome import to_genome
from marbctl.engine.replay import simulate
from marbctl.engine.settings import Settings
from marbctl.engine.swarm import Swarm
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.model.mutation import mutate
from marbctl.world.field import load_field

EMPTY_FIELD = load_field("empty")
GATE_FIELD = load_field("gate")
DEFAULTS = Settings()


def automaton(*states: tuple[int, str, int, list[tuple[str, int]]], initial: int = 1) -> Automaton:
    """An automaton from (id, op, par, [(cond, to), ...]) tuples."""
    return Automaton.from_json(
        {
            "initial": initial,
            "states": [
                {
                    "id": i,
                    "op": op,
                    "par": par,
                    "transitions": [{"to": to, "cond": c} for c, to in ts],
                }
                for i, op, par, ts in states
            ],
        }
    )


def random_automaton(seed: int, mutations: int) -> Automaton:
    rng = np.random.default_rng(seed)
    a = EMPTY
    for _ in range(mutations):
        a = mutate(a, rng)[0]
    return a


@settings(max_examples=60, deadline=None)
@given(
    st.integers(0, 2**32),
    st.integers(1, 400),
    st.lists(st.lists(st.integers(0, 255), min_size=7, max_size=7), min_size=1, max_size=8),
)
def test_a_compiled_condition_evaluates_as_the_condition(
    seed: int, mutations: int, readings: list[list[int]]
) -> None:
    # The kernel's δ takes the first transition whose compiled condition holds; the engines'
    # agreement (tests/engine/test_reference.py) holds that loop against the Python step.
    a = random_automaton(seed, mutations)
    if not a.states:
        return
    arena = Arena()
    g = arena.add(to_genome(a))
    x = arena.arrays
    rows = x.members[x.genomes[g, 0] : x.genomes[g, 0] + x.genomes[g, 1]]
    v = np.array(readings, dtype=np.int64)
    stack = np.empty(max(x.code.shape[0], 1), dtype=np.int8)
    for r in range(v.shape[0]):
        for s, row in zip(a.states, rows, strict=True):
            for j, t in enumerate(s.transitions):
                start, length = x.transitions[x.states[row, 2] + j, 1:3]
                got = kernel.evaluate(x.code, start, length, v, r, stack)
                assert got == t.cond.evaluate(readings[r])


def one(pose: tuple[float, float, float], a: Automaton, cycles: int, **change: object):
    return simulate(EMPTY_FIELD, np.array([pose]), [a], DEFAULTS.model_copy(update=change), cycles)


def test_move_drives_its_distance_in_4_mm_steps_then_stops() -> None:
    t = one((500.0, 490.0, 0.0), automaton((1, "Move", 10, [])), 5)
    np.testing.assert_allclose(t.poses[:, 0, 0], [500, 504, 508, 510, 510, 510])
    np.testing.assert_array_equal(t.poses[:, 0, 1], 490.0)
    np.testing.assert_array_equal(t.moving_cycles, [3])
    np.testing.assert_array_equal(t.states[:, 0], 1)


def test_turns_go_10_degrees_per_cycle_and_wrap() -> None:
    left = one((500.0, 490.0, 355.0), automaton((1, "TurnLeft", 25, [])), 4)
    np.testing.assert_allclose(left.poses[:, 0, 2], [355, 5, 15, 20, 20])
    right = one((500.0, 490.0, 5.0), automaton((1, "TurnRight", 12, [])), 3)
    np.testing.assert_allclose(right.poses[:, 0, 2], [5, 355, 353, 353])
    np.testing.assert_array_equal(left.poses[:, 0, :2], [[500.0, 490.0]] * 5)


def test_every_step_reissues_the_action_and_on_change_does_not() -> None:
    fig2 = automaton((1, "Move", 1, [("h2 >= 30", 2)]), (2, "TurnRight", 1, [("h2 < 30", 1)]))
    once = one((500.0, 490.0, 0.0), fig2, 10)
    every = one((500.0, 490.0, 0.0), fig2, 10, action_restart="every_step")
    np.testing.assert_allclose(once.poses[-1, 0, 0], 501.0)
    np.testing.assert_allclose(every.poses[-1, 0, 0], 510.0)


def test_idle_keeps_the_running_action_and_stop_ends_it() -> None:
    a = automaton(
        (1, "Move", 20, [("true", 2)]),
        (2, "Idle", 1, [("true", 3)]),
        (3, "Idle", 1, [("true", 4)]),
        (4, "Stop", 1, [("true", 5)]),
        (5, "Idle", 1, [("false", 1)]),
    )
    t = one((500.0, 490.0, 0.0), a, 10)
    # The first step already leaves q0 (the robot had no state: a change of state, but to Idle).
    # Cycle 5 returns to q0 by the implicit transition and starts Move 20; the Idle states keep it
    # running, Stop ends it after three steps, and cycle 10 starts it again.
    np.testing.assert_array_equal(t.states[:, 0], [2, 3, 4, 5, 1, 2, 3, 4, 5, 1])
    np.testing.assert_allclose(
        t.poses[:, 0, 0], [500, 500, 500, 500, 500, 504, 508, 512, 512, 512, 516]
    )


def test_a_blocked_step_stays_put_uses_its_budget_and_counts_collisions() -> None:
    # 14 mm from the right wall: a 4 mm step would leave 10 mm < 13 mm.
    t = one((1426.0, 490.0, 0.0), automaton((1, "Move", 20, [])), 50)
    np.testing.assert_array_equal(t.poses[:, 0, 0], 1426.0)
    np.testing.assert_array_equal(t.collisions, [5])
    np.testing.assert_array_equal(t.moving_cycles, [0])
    # Snapshot at cycle 50: no Move is running any more, 5 collisions.
    np.testing.assert_array_equal(t.fitness, [-15.0])


def test_a_step_up_to_exact_contact_is_allowed() -> None:
    t = one((1423.0, 490.0, 0.0), automaton((1, "Move", 8, [])), 2)
    np.testing.assert_allclose(t.poses[:, 0, 0], [1423, 1427, 1427])
    np.testing.assert_array_equal(t.collisions, [1])


def test_the_body_radius_decides_where_a_step_is_blocked() -> None:
    # 24 mm from the right wall, driving at it: a 13 mm disc stops 16 mm from it after two steps
    # of 4 mm (a third would leave 12 mm), a 18.38 mm disc 20 mm from it after one.
    mover = automaton((1, "Move", 40, []))
    small = one((1416.0, 490.0, 0.0), mover, 10)
    large = one((1416.0, 490.0, 0.0), mover, 10, body_radius=18.38)
    assert small.poses[-1, 0, 0] == 1424.0 and small.blocked_cycles.tolist() == [8]
    assert large.poses[-1, 0, 0] == 1420.0 and large.blocked_cycles.tolist() == [9]
    # Robots keep twice the radius between centres.
    pair = np.array([(500.0, 490.0, 0.0), (540.0, 490.0, 0.0)])
    ahead = automaton((1, "Move", 40, []))
    t = simulate(
        EMPTY_FIELD,
        pair,
        [ahead, automaton((1, "Stop", 1, []))],
        DEFAULTS.model_copy(update={"body_radius": 18.38}),
        10,
    )
    assert t.poses[-1, 0, 0] == 500.0 and t.blocked_cycles.tolist() == [10, 0]


def test_collision_counting_alternatives() -> None:
    stuck = automaton((1, "Move", 20, []))
    pose = (1426.0, 490.0, 0.0)
    assert one(pose, stuck, 20, collision_count="contact").collisions[0] == 1
    assert one(pose, stuck, 20, collision_count="snapshot").collisions[0] == 1
    assert one(pose, stuck, 20, collision_count="blocked_cycle").collisions[0] == 5
    # The blocked cycles are counted whatever the rule counts as a collision.
    for rule in ("contact", "snapshot", "blocked_cycle"):
        assert one(pose, stuck, 20, collision_count=rule).blocked_cycles.tolist() == [5]


def test_robots_block_each_other_and_move_in_index_order() -> None:
    # Robot 0 follows robot 1 at 27 mm and moves first: at 23 mm it would overlap, so it is
    # blocked; robot 1 then moves away.
    a = automaton((1, "Move", 4, []))
    poses = np.array([[500.0, 490.0, 0.0], [527.0, 490.0, 0.0]])
    t = simulate(EMPTY_FIELD, poses, [a, a], DEFAULTS, 1)
    np.testing.assert_allclose(t.poses[1, :, 0], [500.0, 531.0])
    np.testing.assert_array_equal(t.collisions, [1, 0])
    # The other way round, the leader moves first and the follower then has room.
    t = simulate(EMPTY_FIELD, poses[::-1].copy(), [a, a], DEFAULTS, 1)
    np.testing.assert_allclose(t.poses[1, :, 0], [531.0, 504.0])
    np.testing.assert_array_equal(t.collisions, [0, 0])


def test_slide_moves_along_the_wall() -> None:
    t = one((1426.0, 490.0, 45.0), automaton((1, "Move", 4, [])), 1, contact="slide")
    assert t.poses[1, 0, 0] == 1426.0
    assert t.poses[1, 0, 1] == pytest.approx(490.0 + 4.0 * np.sin(np.pi / 4))
    np.testing.assert_array_equal(t.collisions, [1])
    np.testing.assert_array_equal(t.moving_cycles, [1])


def test_gate_passes_count_each_crossing_of_the_opening() -> None:
    a = automaton((1, "Move", 40, []))
    t = simulate(GATE_FIELD, np.array([[700.0, 490.0, 0.0]]), [a], DEFAULTS, 10)
    np.testing.assert_array_equal(t.gate_passes, [1])
    back = simulate(GATE_FIELD, np.array([[740.0, 490.0, 180.0]]), [a], DEFAULTS, 10)
    np.testing.assert_array_equal(back.gate_passes, [1])
    # Gate Passing rewards it at the next snapshot.
    task = DEFAULTS.model_copy(update={"task": "gate_passing", "t_snap": 10})
    t = simulate(GATE_FIELD, np.array([[700.0, 490.0, 0.0]]), [a], task, 10)
    np.testing.assert_array_equal(t.fitness, [11.0])


def test_snapshots_and_integer_evaporation() -> None:
    # Moving all the time: +1 at each of 3 snapshots, then f = 3 / 2 -> 1 (int) or 1.5 (float).
    drive = automaton((1, "Move", 4, [("true", 2)]), (2, "Move", 4, [("true", 1)]))
    change = {"t_snap": 10, "t_evap": 30}
    assert one((300.0, 490.0, 0.0), drive, 30, **change).fitness[0] == 1.0
    assert (
        one((300.0, 490.0, 0.0), drive, 30, fitness_arithmetic="float", **change).fitness[0] == 1.5
    )
    # A standing robot earns nothing; with move_op = "state" a Move state is credited anyway.
    spent = automaton((1, "Move", 4, []))
    assert one((300.0, 490.0, 0.0), spent, 20, t_snap=10).fitness[0] == 0.0
    assert one((300.0, 490.0, 0.0), spent, 20, t_snap=10, move_op="state").fitness[0] == 2.0


def test_moved_credit_needs_an_actual_step() -> None:
    pressing = automaton((1, "Move", 4, [("true", 2)]), (2, "Move", 4, [("true", 1)]))
    tried = one((1426.0, 490.0, 0.0), pressing, 10, t_snap=10, collision_count="contact")
    moved = one(
        (1426.0, 490.0, 0.0),
        pressing,
        10,
        t_snap=10,
        collision_count="contact",
        move_credit="moved",
    )
    assert tried.fitness[0] == 1 - 3
    assert moved.fitness[0] == -3


def test_genome_change_keeps_an_existing_state_and_otherwise_restarts_in_q0() -> None:
    a = automaton((1, "Move", 40, [("true", 2)]), (2, "Move", 40, [("false", 1)]))
    swarm = Swarm(EMPTY_FIELD, np.array([[500.0, 490.0, 0.0]]), DEFAULTS, [a])
    swarm.run(1, 1)
    assert swarm.state[0] == 2 and swarm.act_kind[0] == kernel.ACT_MOVE
    same_ids = automaton((1, "TurnLeft", 10, []), (2, "TurnLeft", 10, []), initial=1)
    swarm.set_genome(0, same_ids)
    assert swarm.state[0] == 2 and not swarm.fresh[0]
    assert swarm.act_kind[0] == kernel.ACT_MOVE  # the running action goes on
    other = automaton((7, "TurnLeft", 30, []), initial=7)
    swarm.set_genome(0, other)
    assert swarm.state[0] == 7 and swarm.fresh[0]
    swarm.run(2, 2)
    # q0's action started as a change of state, replacing the Move.
    assert swarm.act_kind[0] == kernel.ACT_LEFT and swarm.poses[0, 2] == 10.0
    swarm.set_genome(0, EMPTY)
    assert swarm.state[0] == 0 and swarm.act_kind[0] == kernel.ACT_NONE
    x = swarm.poses[0].copy()
    swarm.run(3, 10)
    np.testing.assert_array_equal(swarm.poses[0], x)


def test_a_settled_step_is_taken_again_after_a_genome_change_that_keeps_the_state() -> None:
    # A robot whose step kept its state skips the next evaluation while its readings stand
    # (Sensing.settled); a new genome with the same state id must be evaluated.
    stays = automaton((1, "Stop", 1, [("false", 2)]), (2, "TurnLeft", 10, []))
    swarm = Swarm(EMPTY_FIELD, np.array([[500.0, 490.0, 0.0]]), DEFAULTS, [stays])
    swarm.run(1, 3)
    assert swarm.state[0] == 1 and swarm.sensing.settled[0]
    leaves = automaton((1, "Stop", 1, [("true", 2)]), (2, "TurnLeft", 10, []))
    swarm.set_genome(0, leaves)
    assert swarm.state[0] == 1 and not swarm.sensing.settled[0]
    swarm.run(4, 4)
    assert swarm.state[0] == 2 and swarm.poses[0, 2] == 10.0


@pytest.mark.parametrize("mode", ["cone", "rays"])
def test_kernel_readings_equal_sense_of_the_recorded_poses(mode: str) -> None:
    # The kernel re-reads only robots whose pose or neighbourhood changed; every recorded reading
    # must still be what the sensor model gives for the poses at the start of that cycle.
    from marbctl.engine.evolution import run_simulation
    from marbctl.world.placement import initial_poses
    from marbctl.world.sensors import sense

    change = {"sensor_mode": mode}
    evolved = run_simulation(Settings(robots=12, cycles=3000, **change), 3).genomes
    # Half of them drive and turn whenever something is near, so robots often come within reach.
    driver = automaton(
        (1, "Move", 4, [("h2 > 40", 3), ("true", 2)]),
        (2, "Move", 4, [("h2 > 40", 3), ("true", 1)]),
        (3, "TurnRight", 30, [("h2 < 10", 1)]),
    )
    genomes = [driver if i % 2 else g for i, g in enumerate(evolved)]
    start = initial_poses(GATE_FIELD, 12, np.random.default_rng(9))
    chosen = DEFAULTS.model_copy(update=change)
    t = simulate(GATE_FIELD, start, genomes, chosen, 300)
    assert t.moving_cycles.sum() > 500
    for cycle in range(0, 300, 7):
        expected = np.array(sense(GATE_FIELD, t.poses[cycle], chosen))
        np.testing.assert_array_equal(t.sensors[cycle], expected, err_msg=f"cycle {cycle}")


@pytest.mark.parametrize("mode", ["cone", "rays"])
def test_lazy_sensing_changes_nothing(mode: str) -> None:
    # Without a recording the kernel reads only the sensors of each robot's current state, and
    # re-reads them only where the robot or a robot within their reach moved; a recording reads
    # all seven of every robot in every cycle. Both must drive the swarm alike.
    from marbctl.engine.evolution import run_simulation
    from marbctl.world.placement import initial_poses

    change = {"sensor_mode": mode, "recombination": "cross"}
    evolved = run_simulation(Settings(robots=12, cycles=6000, **change), 5).genomes
    # Half of them drive, turn when something is near and stop when something is close, so
    # readings matter and robots come within each other's reach.
    driver = automaton(
        (1, "Move", 4, [("40 < h2", 3), ("h1 > 90", 4), ("true", 2)]),
        (2, "Move", 4, [("h2 > 40", 3), ("true", 1)]),
        (3, "TurnRight", 30, [("h2 < 10", 1)]),
        (4, "Stop", 1, [("h1 < 60", 1)]),
    )
    genomes = [driver if i % 2 else g for i, g in enumerate(evolved)]
    start = initial_poses(GATE_FIELD, 12, np.random.default_rng(4))
    chosen = DEFAULTS.model_copy(update={"sensor_mode": mode})
    recorded = simulate(GATE_FIELD, start, genomes, chosen, 400)
    lazy = Swarm(GATE_FIELD, start, chosen.model_copy(update={"memory_genome": False}), genomes)
    lazy.run(1, 400)
    assert recorded.moving_cycles.sum() > 0
    np.testing.assert_array_equal(lazy.poses, recorded.poses[-1])
    np.testing.assert_array_equal(lazy.state, recorded.states[-1])
    np.testing.assert_array_equal(lazy.fitness, recorded.fitness)
    np.testing.assert_array_equal(lazy.collisions, recorded.collisions)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32), st.integers(1, 400))
def test_a_compiled_states_sensor_mask_is_the_sensors_its_conditions_read(
    seed: int, mutations: int
) -> None:
    a = random_automaton(seed, mutations)
    arena = Arena()
    g = arena.add(to_genome(a))
    x = arena.arrays
    rows = x.members[x.genomes[g, 0] : x.genomes[g, 0] + x.genomes[g, 1]]
    by_id = dict(zip([s.id for s in a.states], rows.tolist(), strict=True))
    for state in a.states:
        texts = [str(t.cond) for t in state.transitions]
        read = sum(1 << (int(k) - 1) for k in set(re.findall(r"h(\d)", " ".join(texts))))
        mask = int(x.states[by_id[state.id], 4])
        if any("true" in c or "false" in c for c in texts):
            # Constant operands of AND/OR fold away, and the sensors under them with them.
            assert mask & ~read == 0
        else:
            assert mask == read


def test_kernel_config_has_one_type_per_slot() -> None:
    cfg = kernel.kernel_config(Settings(evaporation=3, body_radius=15), GATE_FIELD)
    assert cfg._fields == tuple(kernel.SETTING_SLOTS)
    for name, (kind, _) in kernel.SETTING_SLOTS.items():
        assert type(getattr(cfg, name)) is kind, name
    assert (
        cfg.evaporation == 3.0
        and cfg.has_gate
        and not kernel.kernel_config(DEFAULTS, EMPTY_FIELD).has_gate
    )


def _variants() -> list[object]:
    """Arguments numba types alike or apart: dtypes, dimensions, layouts, flags, tuples."""
    c = np.zeros((4, 3))
    readonly = np.zeros((4, 3))
    readonly.flags.writeable = False
    return [
        c,
        np.ones((5, 3)),  # another shape, the same type
        c.T,  # Fortran order
        c[:, ::2],  # neither
        c.astype(np.int32),
        np.zeros(4),
        readonly,
        (c, np.zeros(4)),
        (np.ones((2, 3)), np.ones(7)),
        kernel.Recording(poses=np.zeros((0, 0, 0)), sensors=c, states=c),
        kernel.Recording(poses=np.zeros((0, 0, 0)), sensors=c, states=c.T),
        3,
        True,
        2.5,
    ]


@pytest.mark.parametrize("i", range(len(_variants())))
def test_type_keys_are_equal_exactly_where_numba_types_are(i: int) -> None:
    variants = _variants()
    x = variants[i]
    for y in variants:
        assert (kernel._type_key(x) == kernel._type_key(y)) == (typeof(x) == typeof(y))
