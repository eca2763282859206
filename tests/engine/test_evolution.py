"""Whole runs: determinism, the schedule's bookkeeping, every setting, selection."""

from __future__ import annotations

import subprocess
import sys
from typing import get_args

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marbctl.engine import events
from marbctl.engine.arena import Arena
from marbctl.engine.evolution import _Run, run_simulation
from marbctl.engine.result import SNAPSHOT_DTYPE, RunResult
from marbctl.engine.settings import Settings
from marbctl.model.automaton import EMPTY, Automaton
from marbctl.model.mutation import FreshOperands, mutated
from marbctl.model.recombination import best_parent
from marbctl.world.field import load_field
from marbctl.world.placement import initial_poses

SHORT = Settings(robots=10, cycles=2000, record_interval=500)


def _same(a: RunResult, b: RunResult) -> None:
    np.testing.assert_array_equal(a.fitness, b.fitness)
    # Bytes, not values: NaN (nothing stored) must compare equal to itself.
    assert a.snapshots.tobytes() == b.snapshots.tobytes()
    assert a.genomes == b.genomes
    assert a.memory_genomes == b.memory_genomes


def test_same_seed_same_run_bit_for_bit() -> None:
    _same(run_simulation(SHORT, 7), run_simulation(SHORT, 7))


def test_different_seeds_differ() -> None:
    a = run_simulation(SHORT, 1)
    b = run_simulation(SHORT, 2)
    assert not np.array_equal(a.snapshots["x"], b.snapshots["x"])


def test_a_run_in_another_process_is_identical() -> None:
    here = run_simulation(SHORT, 11)
    script = (
        "import sys, numpy as np\n"
        "from marbctl.engine.evolution import run_simulation\n"
        "from marbctl.engine.settings import Settings\n"
        "r = run_simulation(Settings(robots=10, cycles=2000, record_interval=500), 11)\n"
        "sys.stdout.buffer.write(r.snapshots.tobytes())\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, capture_output=True, timeout=120
    ).stdout
    assert out == here.snapshots.tobytes()


def test_a_run_calls_no_compiled_code_from_python_but_the_kernel_and_map_loading() -> None:
    # Each compiled function called from Python is machine code of its own, with copies of
    # everything it calls, that a worker loads: a run whose arena grows all the time (two rows
    # of each kind at first) finishes its stopped events in the kernel, and writes the empty
    # genome without the compiled append. The run here first writes numba's cache, which the
    # other process loads.
    run_simulation(SHORT.model_copy(update={"recombination": "cross"}), 5)
    script = (
        "import numba\n"
        "from marbctl.engine import arena, evolution, swarm\n"
        "from marbctl.engine.settings import Settings\n"
        "swarm.Arena = lambda rows: arena.Arena(rows=2)\n"
        "evolution.run_simulation(Settings(robots=10, cycles=2000, recombination='cross'), 5)\n"
        "import gc\n"
        "print(sorted(f.py_func.__name__ for f in gc.get_objects()\n"
        "             if isinstance(f, numba.core.registry.CPUDispatcher) and f.overloads))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], check=True, capture_output=True, text=True, timeout=300
    ).stdout
    assert out.strip() == "['load_maps', 'run_cycles']"


def test_result_shapes_and_records() -> None:
    r = run_simulation(SHORT, 3)
    assert r.fitness.shape == (10,)
    assert len(r.genomes) == len(r.memory_genomes) == 10
    assert r.snapshots.dtype == SNAPSHOT_DTYPE
    np.testing.assert_array_equal(np.unique(r.snapshots["cycle"]), [500, 1000, 1500, 2000])
    last = r.snapshots[r.snapshots["cycle"] == 2000]
    np.testing.assert_array_equal(last["fitness"], r.fitness)
    np.testing.assert_array_equal(last["collisions"], r.collisions)
    np.testing.assert_array_equal(last["moving_cycles"], r.moving_cycles)
    np.testing.assert_array_equal(last["blocked_cycles"], r.blocked_cycles)
    # Under the default rule every blocked cycle is one collision.
    np.testing.assert_array_equal(r.blocked_cycles, r.collisions)
    np.testing.assert_array_equal(last["states"], [len(a.states) for a in r.genomes])
    # Counters are cumulative.
    by_robot = r.snapshots.reshape(4, 10)
    assert np.all(np.diff(by_robot["collisions"], axis=0) >= 0)
    assert np.all(np.diff(by_robot["moving_cycles"], axis=0) >= 0)
    assert np.all(np.diff(by_robot["blocked_cycles"], axis=0) >= 0)
    # Stored fitness is NaN exactly where nothing is stored.
    stored = [g is not None for g in r.memory_genomes]
    np.testing.assert_array_equal(~np.isnan(r.memory_fitness), stored)


def _nearest_groups(poses: np.ndarray, p: int) -> np.ndarray:
    rows = np.zeros((len(poses), min(p, len(poses))), dtype=np.int64)
    sizes = np.zeros(len(poses), dtype=np.int64)
    assert events.nearest_groups(poses, p, rows, sizes) == len(poses)
    assert (sizes == rows.shape[1]).all()
    return rows


def test_parent_groups_are_self_then_nearest_ties_by_index() -> None:
    poses = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 0.0], [-30.0, 0.0, 0.0], [0.0, 100.0, 0.0]])
    groups = _nearest_groups(poses, 3)
    np.testing.assert_array_equal(groups[0], [0, 1, 2])
    np.testing.assert_array_equal(groups[1], [1, 0, 2])
    np.testing.assert_array_equal(groups[3], [3, 0, 1])
    assert _nearest_groups(poses, 10).shape == (4, 4)


@given(
    st.lists(
        st.tuples(st.integers(-5, 5), st.integers(-5, 5)), min_size=1, max_size=12, unique=True
    ),
    st.integers(1, 14),
)
def test_parent_groups_are_a_stable_sort_by_distance(points: list[tuple[int, int]], p: int) -> None:
    # Integer positions on a small grid: many robots at equal distances.
    poses = np.array([[10.0 * x, 10.0 * y, 0.0] for x, y in points])
    x, y = poses[:, 0], poses[:, 1]
    d2 = (x[:, None] - x[None, :]) ** 2 + (y[:, None] - y[None, :]) ** 2
    np.fill_diagonal(d2, -1.0)
    expected = np.argsort(d2, axis=1, kind="stable")[:, : min(p, len(poses))]
    np.testing.assert_array_equal(_nearest_groups(poses, p), expected)


ALTERNATIVES = [
    {"action_restart": "every_step"},
    {"collision_count": "contact"},
    {"collision_count": "snapshot"},
    {"move_credit": "moved"},
    {"contact": "slide"},
    {"fitness_arithmetic": "float"},
    {"tie": "lowest_index"},
    {"move_op": "state"},
    {"memory_restore": "before_reproduction"},
    {"sensor_formula": "printed"},
    {"sensor_mode": "rays"},
    {"recombination": "cross"},
    {"task": "gate_passing"},
    {"field": "complex"},
    {"memory_genome": False},
    {"parents": 1},
    {"fresh_operands": "balanced"},
    {"start_clearance": 30.0},
    {"start_region": 0.5},
    {"reproduction_fitness": "inherit"},
    {"restore_fitness": "stored"},
    {"memory_store": "interval"},
    {"memory_decay": "evaporate"},
    {"memory_value": "fitness"},
    {"final_events": "skip"},
]


@pytest.mark.parametrize("change", ALTERNATIVES, ids=lambda c: "-".join(map(str, c.values())))
def test_every_alternative_runs(change: dict[str, object]) -> None:
    settings = SHORT.model_copy(update=change)
    r = run_simulation(settings, 5)
    assert r.settings == settings
    assert r.snapshots.shape == (40,)
    assert np.all(np.isfinite(r.fitness))


def test_a_run_places_and_mutates_with_its_settings(monkeypatch: pytest.MonkeyPatch) -> None:
    settings = SHORT.model_copy(
        update={"fresh_operands": "balanced", "start_clearance": 25.0, "start_region": 0.6}
    )
    expected = initial_poses(
        load_field("empty"), 10, np.random.default_rng(4), clearance=25.0, region=0.6
    )
    np.testing.assert_array_equal(_Run(settings, 4, None).swarm.poses, expected)
    # Every robot mutates at cycle 100 with the run's next value after its placement, in robot
    # order, under the run's fresh_operands reading.
    for fresh in get_args(FreshOperands):
        rng = np.random.default_rng(4)
        initial_poses(load_field("empty"), 10, rng, clearance=25.0, region=0.6)
        xs = rng.bit_generator.random_raw(10).tolist()
        at_100 = settings.model_copy(update={"cycles": 100, "fresh_operands": fresh})
        genomes = run_simulation(at_100, 4).genomes
        assert list(genomes) == [mutated(EMPTY, x, fresh) for x in xs]


AHEAD = "((h2 > 20 OR h1 > 20) OR (h3 > 60 OR h7 > 60))"
#: A collision avoider: drive 4 mm per cycle (two Move states alternating, so each step starts a
#: fresh action) and turn left while something is ahead.
AVOIDER = Automaton.from_json(
    {
        "initial": 1,
        "states": [
            {
                "id": 1,
                "op": "Move",
                "par": 4,
                "transitions": [{"to": 2, "cond": AHEAD}, {"to": 3, "cond": "true"}],
            },
            {
                "id": 3,
                "op": "Move",
                "par": 4,
                "transitions": [{"to": 2, "cond": AHEAD}, {"to": 1, "cond": "true"}],
            },
            {
                "id": 2,
                "op": "TurnLeft",
                "par": 10,
                "transitions": [{"to": 4, "cond": AHEAD}, {"to": 1, "cond": "true"}],
            },
            {
                "id": 4,
                "op": "TurnLeft",
                "par": 10,
                "transitions": [{"to": 2, "cond": AHEAD}, {"to": 1, "cond": "true"}],
            },
        ],
    }
)


@pytest.mark.parametrize("seed", [1, 2])
def test_selection_spreads_a_good_avoider_with_5_parents_and_not_with_1(seed: int) -> None:
    start = [AVOIDER] + [EMPTY] * 25
    spread = run_simulation(Settings(parents=5, cycles=4000), seed, initial_genomes=start)
    alone = run_simulation(Settings(parents=1, cycles=4000), seed, initial_genomes=start)
    assert spread.successful_robots >= 20
    assert alone.successful_robots <= 2


def test_memory_genome_stores_the_best_fitness_after_snapshots() -> None:
    settings = Settings(parents=1, robots=8, cycles=3000, record_interval=50)
    r = run_simulation(settings, 4, initial_genomes=[AVOIDER] * 8)
    rows = r.snapshots.reshape(-1, 8)
    stored = np.nan_to_num(rows["stored_fitness"], nan=-np.inf)
    # Stored fitness never decreases and never evaporates.
    assert np.all(np.diff(stored, axis=0) >= 0)
    # Right after a snapshot (cycles that are not evaporation cycles), a positive fitness is
    # at most what is stored.
    after_snapshot = (rows["cycle"] % settings.t_evap != 0) & (rows["fitness"] > 0)
    assert after_snapshot.any()
    assert np.all(stored[after_snapshot] >= rows["fitness"][after_snapshot])
    assert all(g is not None for g in r.memory_genomes)


def _restore(run: _Run) -> None:
    # The restore of a cycle on which every robot's falls (the clock's phase is 0).
    swarm = run.swarm
    t = run.settings.memory_interval
    events.restore(
        t, swarm.cfg, swarm.arena.arrays, swarm.program(), swarm.robots, swarm.sensing, swarm.events
    )


def test_restore_replaces_a_non_positive_genome_with_the_stored_one() -> None:
    run = _Run(Settings(robots=3, cycles=100), 1, [AVOIDER, AVOIDER, EMPTY])
    other = EMPTY
    run.memory[:] = [run.swarm.add(AVOIDER), run.swarm.add(AVOIDER), -1]
    run.swarm.set_genome(0, other)
    run.swarm.set_genome(1, other)
    run.swarm.fitness[:] = [0.0, 2.0, -5.0]
    _restore(run)
    assert run.swarm.genomes == [AVOIDER, EMPTY, EMPTY]


def test_restore_with_stored_fitness_brings_the_stored_value_back() -> None:
    run = _Run(Settings(robots=3, cycles=100, restore_fitness="stored"), 1, [AVOIDER] * 3)
    run.memory[:] = [run.swarm.add(AVOIDER), run.swarm.add(AVOIDER), -1]
    run.swarm.stored[:] = [7.0, 9.0, 0.0]
    run.swarm.has_stored[:] = [True, True, False]
    run.swarm.set_genome(0, EMPTY)
    run.swarm.fitness[:] = [0.0, 2.0, -5.0]
    _restore(run)
    assert run.swarm.genomes == [AVOIDER, AVOIDER, AVOIDER]
    np.testing.assert_array_equal(run.swarm.fitness, [7.0, 2.0, -5.0])


#: Avoiders and empty genomes mixed, so that the swarm's fitness values differ at the first
#: reproduction (cycle 200).
MIXED = [AVOIDER if i % 3 == 0 else EMPTY for i in range(12)]


def _at_200(**change: object) -> RunResult:
    """A run that ends at its first reproduction; the robot keeps its value unless told."""
    change = {"reproduction_fitness": "keep", **change}
    settings = Settings(robots=12, cycles=200, record_interval=100, **change)
    return run_simulation(settings, 3, initial_genomes=MIXED)


def test_final_events_skip_reads_the_population_before_the_last_genome_events() -> None:
    skipped = _at_200(final_events="skip", parents=12, tie="lowest_index")
    applied = _at_200(parents=12, tie="lowest_index")
    # The last block's genomes are those after cycle 100's mutation: a run of 199 cycles ends
    # with them too, having had no genome event since.
    before = run_simulation(
        Settings(
            robots=12,
            cycles=199,
            record_interval=100,
            parents=12,
            tie="lowest_index",
            reproduction_fitness="keep",
        ),
        3,
        initial_genomes=MIXED,
    )
    assert skipped.genomes == before.genomes
    assert applied.genomes != skipped.genomes
    np.testing.assert_array_equal(skipped.fitness, applied.fitness)
    assert skipped.snapshots.tobytes() != applied.snapshots.tobytes()


@pytest.mark.parametrize("recombination", ["trivial", "cross"])
def test_inherited_fitness_is_the_value_of_the_parent_whose_genome_was_taken(
    recombination: str,
) -> None:
    common = {"parents": 12, "tie": "lowest_index", "recombination": recombination}
    before = _at_200(final_events="skip", **common).fitness
    assert len(set(before.tolist())) > 1
    kept = _at_200(**common)
    inherited = _at_200(reproduction_fitness="inherit", **common)
    np.testing.assert_array_equal(kept.fitness, before)
    if recombination == "trivial":
        # One group of all 12: everyone clones the best, lowest index first, and takes its value.
        np.testing.assert_array_equal(inherited.fitness, np.full(12, before.max()))
    else:
        # Cross draws its topology parent fitness-proportionally: only positive values are
        # chosen while any parent is positive.
        assert set(inherited.fitness.tolist()) <= {f for f in before.tolist() if f > 0}
    # The value follows the genome; the genome events themselves are the same.
    assert inherited.genomes == kept.genomes


def test_interval_store_keeps_the_best_value_seen_at_the_memory_interval() -> None:
    settings = Settings(
        parents=1,
        robots=8,
        cycles=5000,
        record_interval=500,
        memory_interval=500,
        memory_store="interval",
    )
    r = run_simulation(settings, 4, initial_genomes=[AVOIDER] * 8)
    rows = r.snapshots.reshape(-1, 8)
    best = np.maximum.accumulate(rows["fitness"], axis=0)
    expected = np.where(best > 0, best, np.nan)
    assert np.isfinite(expected).any()
    np.testing.assert_array_equal(rows["stored_fitness"], expected)
    every_snapshot = run_simulation(
        settings.model_copy(update={"memory_store": "snapshot"}), 4, initial_genomes=[AVOIDER] * 8
    )
    stored = every_snapshot.snapshots.reshape(-1, 8)["stored_fitness"]
    assert np.all(np.nan_to_num(stored, nan=0) >= np.nan_to_num(expected, nan=0))
    assert np.any(np.nan_to_num(stored, nan=0) > np.nan_to_num(expected, nan=0))


def test_an_evaporating_stored_value_decays_with_the_fitness() -> None:
    settings = Settings(
        parents=1, robots=8, cycles=3000, record_interval=50, memory_decay="evaporate"
    )
    r = run_simulation(settings, 4, initial_genomes=[AVOIDER] * 8)
    rows = r.snapshots.reshape(-1, 8)
    stored = rows["stored_fitness"]
    falls = np.diff(np.nan_to_num(stored, nan=-np.inf), axis=0) < 0
    assert falls.any()
    # A fall happens only on an evaporation cycle, to the truncated half of the value after that
    # cycle's snapshot (which may first have stored a better one).
    cycles = rows["cycle"][1:][falls]
    assert np.all(cycles % settings.t_evap == 0)
    assert np.all(stored[1:][falls] >= np.trunc(stored[:-1][falls] / 2.0))
    assert np.any(stored[1:][falls] == np.trunc(stored[:-1][falls] / 2.0))
    kept = run_simulation(
        settings.model_copy(update={"memory_decay": "none"}), 4, initial_genomes=[AVOIDER] * 8
    ).snapshots["stored_fitness"]
    assert np.all(np.diff(np.nan_to_num(kept.reshape(-1, 8), nan=-np.inf), axis=0) >= 0)


def test_the_earned_reading_stores_the_value_without_what_was_inherited() -> None:
    settings = Settings(robots=3, cycles=300, parents=1, memory_value="earned")
    run = _Run(settings, 1, [AVOIDER] * 3)
    swarm = run.swarm
    swarm.fitness[:] = [10.0, 10.0, 0.0]
    swarm.inherited[:] = [8.0, 0.0, 0.0]
    swarm.run(1, settings.t_snap)
    earned = swarm.fitness - np.array([8.0, 0.0, 0.0])
    assert swarm.has_stored[0] and swarm.has_stored[1]
    np.testing.assert_array_equal(swarm.stored[:2], earned[:2])
    assert swarm.stored[0] < swarm.fitness[0]
    # The inherited part evaporates like the fitness (truncated under int arithmetic).
    swarm.run(settings.t_snap + 1, settings.t_evap)
    np.testing.assert_array_equal(swarm.inherited, [4.0, 0.0, 0.0])


def _reproduce(run: _Run, t: int, groups: list[list[int]]) -> None:
    # Each group's first robot receives a child of the group after cycle t, as a cycle's
    # reproduction gives it.
    swarm = run.swarm
    rows, sizes = swarm.events.rows, swarm.events.sizes
    rows[:] = 0
    for g, group in enumerate(groups):
        rows[g, : len(group)] = group
        sizes[g] = len(group)
    done = events.mate(
        t,
        len(groups),
        0,
        swarm.cfg,
        swarm.arena.arrays,
        swarm.program(),
        swarm.robots,
        swarm.sensing,
        swarm.counters,
        swarm.events,
    )
    assert done


def test_a_robot_inherits_only_from_another_robot_and_only_a_positive_value() -> None:
    settings = Settings(robots=3, cycles=100, memory_value="earned", fitness_arithmetic="float")
    run = _Run(settings, 1, [AVOIDER, EMPTY, AVOIDER])
    swarm = run.swarm
    swarm.fitness[:] = [1.0, 5.0, -3.0]
    swarm.inherited[:] = [0.0, 2.0, 0.0]
    # Robot 0 clones robot 1 (fitter), robot 1 keeps its own, robot 2 clones robot 0.
    _reproduce(run, 200, [[0, 1], [1, 0], [2, 0]])
    np.testing.assert_array_equal(swarm.fitness, [5.0, 5.0, 1.0])
    np.testing.assert_array_equal(swarm.inherited, [5.0, 2.0, 1.0])
    # A negative value taken with a genome is no gift: nothing to discount.
    swarm.fitness[:] = [-4.0, -6.0, 1.0]
    _reproduce(run, 200, [[1, 0]])
    np.testing.assert_array_equal(swarm.fitness, [-4.0, -4.0, 1.0])
    np.testing.assert_array_equal(swarm.inherited, [5.0, 0.0, 1.0])


def test_the_interval_store_reads_the_earned_value_too() -> None:
    settings = Settings(robots=3, cycles=100, memory_value="earned", memory_store="interval")
    run = _Run(settings, 1, [AVOIDER] * 3)
    swarm = run.swarm
    swarm.fitness[:] = [6.0, 6.0, 2.0]
    swarm.inherited[:] = [6.0, 1.0, 0.0]
    swarm.memory_offset[:] = 0
    events.store(settings.memory_interval, swarm.cfg, swarm.robots, swarm.events)
    np.testing.assert_array_equal(swarm.has_stored, [False, True, True])
    np.testing.assert_array_equal(swarm.stored[1:], [5.0, 2.0])


def test_the_earned_reading_is_the_fitness_where_nothing_is_inherited() -> None:
    for change in ({"reproduction_fitness": "keep"}, {"memory_genome": False}):
        settings = Settings(robots=8, cycles=3000, record_interval=500, **change)
        plain = run_simulation(settings.model_copy(update={"memory_value": "fitness"}), 6)
        earned = run_simulation(settings.model_copy(update={"memory_value": "earned"}), 6)
        assert plain.snapshots.tobytes() == earned.snapshots.tobytes()
        assert plain.genomes == earned.genomes


@settings(max_examples=300, deadline=None)
@given(
    st.lists(
        st.lists(st.integers(-2, 2), min_size=1, max_size=6).map(lambda v: [float(x) for x in v]),
        min_size=1,
        max_size=8,
    ),
    st.sampled_from(["self", "lowest_index"]),
    st.booleans(),
    st.integers(0, 2**32 - 1),
)
def test_best_parents_of_many_groups_are_best_parent_of_each(
    values: list[list[float]], tie: str, own_streams: bool, seed: int
) -> None:
    # Small integer values, so that most groups tie; robot indices in no particular order.
    order = np.random.default_rng(seed).permutation(64)
    groups = [order[: len(v)].tolist() for v in values]
    p = max(map(len, values))
    rows = np.array([[*g, *[0] * (p - len(g))] for g in groups], dtype=np.int64)
    weights = np.array([[*v, *[9.0] * (p - len(v))] for v in values])
    sizes = np.array([len(v) for v in values], dtype=np.int64)

    def generators() -> np.random.Generator | list[np.random.Generator]:
        rng = np.random.default_rng(seed)
        return rng.spawn(len(values)) if own_streams else rng

    batched, single = generators(), generators()
    bests, tied = events.ties(weights, sizes)
    lowest_index = tie == "lowest_index"
    if lowest_index:
        tied[:] = 0
    # One value for each group that breaks a tie at random, from its generator, in group order.
    picks = np.zeros(len(sizes), dtype=np.uint64)
    for g in np.flatnonzero(tied).tolist():
        rng = batched[g] if isinstance(batched, list) else batched
        picks[g] = rng.bit_generator.random_raw()
    chosen = events.best_of_groups(weights, rows, sizes, lowest_index, bests, tied, picks)
    expected = [
        best_parent(
            g,
            v,
            single[k] if isinstance(single, list) else single,
            tie=tie,
            indices=g,
        )
        for k, (g, v) in enumerate(zip(groups, values, strict=True))
    ]
    assert chosen.tolist() == expected
    # The same draws: every generator is where the model's is.
    after = batched if isinstance(batched, list) else [batched]
    model = single if isinstance(single, list) else [single]
    assert [r.bit_generator.random_raw() for r in after] == [
        r.bit_generator.random_raw() for r in model
    ]


def test_a_run_whose_arena_grows_all_the_time_is_the_same_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    settings = SHORT.model_copy(update={"recombination": "cross", "mating": "encounter"})
    roomy = [run_simulation(settings, 3), run_simulation(SHORT, 3)]
    # An arena of two rows of each kind grows at almost every genome event, replacing the arrays
    # the kernel reads.
    monkeypatch.setattr("marbctl.engine.swarm.Arena", lambda rows: Arena(rows=2))
    for a, b in zip(roomy, [run_simulation(settings, 3), run_simulation(SHORT, 3)], strict=True):
        _same(a, b)


def test_a_run_whose_draws_are_refilled_all_the_time_is_the_same_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    settings = SHORT.model_copy(update={"recombination": "cross"})
    runs = [settings, settings.model_copy(update={"mating": "encounter"})]
    roomy = [run_simulation(s, 3) for s in runs]
    # A buffer of one value per stream runs dry at almost every event and is widened for every
    # Cross child.
    monkeypatch.setattr("marbctl.engine.evolution.CLOCK_DRAWS", 1)
    monkeypatch.setattr("marbctl.engine.evolution.OWN_DRAWS", 1)
    for a, s in zip(roomy, runs, strict=True):
        b = run_simulation(s, 3)
        _same(a, b)
        np.testing.assert_array_equal(a.genome_bytes, b.genome_bytes)


@pytest.mark.parametrize(
    "change",
    [
        {"recombination": "cross"},
        {"mating": "encounter", "recombination": "cross"},
        {"mating": "encounter", "memory_store": "interval"},
    ],
    ids=lambda c: "-".join(map(str, c.values())),
)
def test_a_run_that_drops_unheld_genomes_all_the_time_is_the_same_run(
    change: dict[str, object], monkeypatch: pytest.MonkeyPatch
) -> None:
    settings = SHORT.model_copy(update={"robots": len(MIXED), "record_interval": 100, **change})
    kept = _Run(settings, 4, MIXED).run()
    compactions = [0]
    compact = _Run.compact

    def counted(run: _Run) -> None:
        compactions[0] += 1
        compact(run)
        run.compact_at = 0  # and again at the next block

    monkeypatch.setattr(_Run, "compact", counted)
    monkeypatch.setattr("marbctl.engine.evolution.COMPACT_ROWS", 0)
    dropped = _Run(settings, 4, MIXED).run()
    assert compactions[0] > 10
    _same(kept, dropped)
    np.testing.assert_array_equal(kept.matings, dropped.matings)
    np.testing.assert_array_equal(kept.genome_bytes, dropped.genome_bytes)
