"""Mating by encounter: the rule, the timers' own phases, the counts, and the genome events in the
kernel that agree bit for bit with the same events left to the caller."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from marbctl.engine import kernel
from marbctl.engine.events import evaporated_to_phase, since_evaporation
from marbctl.engine.evolution import _Run, run_simulation, watch_run
from marbctl.engine.result import RunResult
from marbctl.engine.settings import Settings
from marbctl.model.wire import wire_size
from marbctl.world.sensors import A_ROBOT, ROBOT_RADIUS_MM, SENSOR_OFFSET_MM
from tests.engine.test_golden_runs import run_digest

# A dense start, so that robots meet from the first cycles on.
ENCOUNTER = Settings(
    robots=12, cycles=4000, record_interval=500, mating="encounter", start_region=0.4
)


def test_the_default_range_is_where_the_side_sensors_stop_seeing_a_robot() -> None:
    # d(x) = 255 * 51 ** ((13 - 2x) / 150) falls below 1 at x = (13 + 150 log_51 255) / 2 from
    # the robot's centre to the other's body; the range counts centre to centre.
    body = (SENSOR_OFFSET_MM + 150 * np.log(255) / np.log(51)) / A_ROBOT
    assert Settings().mating_range == pytest.approx(body + ROBOT_RADIUS_MM, abs=0.5)


def test_encounter_refuses_the_clocks_per_robot_snapshot_reading() -> None:
    with pytest.raises(ValueError, match="per_robot"):
        Settings(mating="encounter", snapshot_phase="per_robot")


def test_each_robot_keeps_timers_of_its_own_phase() -> None:
    run = _Run(ENCOUNTER, 3, None)
    swarm = run.swarm
    for phases in (swarm.snap_offset, swarm.evap_offset, swarm.memory_offset):
        assert len(set(phases.tolist())) > 1
    assert len(set(run.swarm.events.mutation_offset.tolist())) > 1
    assert swarm.next_mate.min() >= 1
    assert swarm.next_mate.max() <= ENCOUNTER.mating_interval
    clock = _Run(ENCOUNTER.model_copy(update={"mating": "clock"}), 3, None).swarm
    assert not clock.snap_offset.any() and not clock.evap_offset.any()


CASES: list[dict[str, Any]] = [
    {},
    {"recombination": "cross"},
    {"parents": 2, "task": "gate_passing"},
    {"parents": 8, "recombination": "cross", "memory_genome": False},
    {"mating_range": 40.0},
    {"memory_restore": "before_reproduction", "restore_fitness": "stored"},
    {"memory_store": "interval", "reproduction_fitness": "keep"},
    {"final_events": "skip", "cycles": 3000},
    {"parents": 1},
    {"mating_interval": 37, "mutation_interval": 30, "memory_interval": 70},
    {"tie": "lowest_index", "fitness_arithmetic": "float"},
    {"memory_genome": False, "reproduction_fitness": "keep", "mating_range": 250.0},
]


@pytest.mark.parametrize("change", CASES, ids=lambda c: "-".join(map(str, c.values())) or "default")
def test_the_kernels_genome_events_are_those_the_caller_makes(change: dict[str, Any]) -> None:
    # defer: the kernel stops before every cycle's genome events and the caller makes them.
    for mating in ("encounter", "clock"):
        settings = ENCOUNTER.model_copy(update={**change, "mating": mating})
        inside = _Run(settings, 7, None).run()
        outside = _Run(settings, 7, None, defer=True).run()
        assert run_digest(inside) == run_digest(outside)
        np.testing.assert_array_equal(inside.matings, outside.matings)
        np.testing.assert_array_equal(inside.genome_bytes, outside.genome_bytes)


def test_the_kernel_returns_only_for_records_room_and_draws(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    calls = [0]
    compiled_run_cycles = kernel.compiled_run_cycles

    def counting(*args: Any) -> Callable[..., int]:
        run_cycles = compiled_run_cycles(*args)

        def counted(*args: Any) -> int:
            calls[0] += 1
            return run_cycles(*args)

        return counted

    monkeypatch.setattr(kernel, "compiled_run_cycles", counting)
    settings = ENCOUNTER.model_copy(update={"recombination": "cross", "cycles": 8000})
    run = _Run(settings, 7, None)
    result = run.run()
    records = settings.cycles // settings.record_interval
    assert result.matings.sum() > 10 * records
    # Each return beyond the records refilled a stream's buffer or grew the arena.
    assert records <= calls[0] <= records + 2 * settings.robots + 20


def test_a_run_is_a_function_of_its_seed() -> None:
    a = run_simulation(ENCOUNTER, 5)
    b = run_simulation(ENCOUNTER, 5)
    c = run_simulation(ENCOUNTER, 6)
    assert run_digest(a) == run_digest(b)
    assert run_digest(a) != run_digest(c)


def _watched(settings: Settings, seed: int = 2) -> tuple[Any, RunResult]:
    watch = watch_run(settings, seed, 1, settings.cycles)
    return watch, watch.result


def test_robots_mate_with_the_nearest_robots_in_range_after_their_refractory_time() -> None:
    settings = ENCOUNTER.model_copy(update={"parents": 4, "cycles": 3000})
    watch, result = _watched(settings)
    assert watch.matings
    poses = watch.trajectory.poses
    last: dict[int, int] = {}
    range2 = settings.mating_range**2
    for m in watch.matings:
        xy = poses[m.cycle, :, :2]  # row c: the poses after cycle c
        d2 = ((xy - xy[m.robot]) ** 2).sum(axis=1)
        d2[m.robot] = np.inf
        within = [j for j in np.argsort(d2, kind="stable").tolist() if d2[j] <= range2]
        assert m.parents[0] == m.robot
        assert list(m.parents[1:]) == within[: settings.parents - 1]
        assert m.source in m.parents
        if m.robot in last:
            assert m.cycle - last[m.robot] >= settings.mating_interval
        last[m.robot] = m.cycle
    counts = np.bincount([m.robot for m in watch.matings], minlength=settings.robots)
    np.testing.assert_array_equal(counts, result.matings)


def test_two_robots_that_meet_each_mate_with_the_others_genome_as_it_was() -> None:
    settings = ENCOUNTER.model_copy(update={"parents": 2, "cycles": 3000})
    watch, _ = _watched(settings, seed=4)
    by_cycle: dict[int, dict[int, tuple[int, ...]]] = {}
    for m in watch.matings:
        by_cycle.setdefault(m.cycle, {})[m.robot] = m.parents
    pairs = [
        (a, b)
        for group in by_cycle.values()
        for a, parents in group.items()
        for b in parents[1:]
        if b in group and group[b][1:] == (a,)
    ]
    assert pairs, "no two robots met each other in one cycle"


def test_genome_bytes_are_what_each_mating_received() -> None:
    for recombination in ("trivial", "cross"):
        settings = ENCOUNTER.model_copy(update={"recombination": recombination})
        watch, result = _watched(settings)
        received = np.zeros(settings.robots, dtype=np.int64)
        for m in watch.matings:
            received[m.robot] += m.received
            if recombination == "trivial" and m.source == m.robot:
                assert m.received == 0
        np.testing.assert_array_equal(received, result.genome_bytes)
        assert result.genome_bytes.sum() > 0
        last = result.snapshots[result.snapshots["cycle"] == settings.cycles]
        np.testing.assert_array_equal(last["matings"], result.matings)
        np.testing.assert_array_equal(last["genome_bytes"], result.genome_bytes)


def test_under_the_clock_every_robot_mates_at_every_reproduction() -> None:
    settings = ENCOUNTER.model_copy(update={"mating": "clock", "recombination": "cross"})
    watch, result = _watched(settings)
    assert (result.matings == settings.cycles // settings.reproduction_interval).all()
    first = [m for m in watch.matings if m.cycle == settings.reproduction_interval]
    assert [m.robot for m in first] == list(range(settings.robots))
    assert all(len(m.parents) == settings.parents for m in first)
    assert sum(m.received for m in watch.matings) == result.genome_bytes.sum()


def test_cross_sends_every_partners_genome() -> None:
    settings = ENCOUNTER.model_copy(update={"recombination": "cross", "cycles": 2000})
    run = _Run(settings, 9, None, log=True)
    run.run()
    assert run.log
    # Genomes are only empty before a robot's first mutation: every later mating receives bytes.
    late = [m for m in run.log if m.cycle > 1000]
    assert all(m.received >= 2 * (len(m.parents) - 1) for m in late)
    assert wire_size(run.swarm.genomes[0]) >= 2


@given(t=st.integers(0, 60), phase=st.integers(0, 6))
def test_since_evaporation_counts_from_the_latest_cycle_of_the_robots_phase(
    t: int, phase: int
) -> None:
    latest = max(c for c in range(t - 7, t + 1) if c % 7 == phase)
    assert since_evaporation(t, phase, 7) == t - latest


def _evaporated(value: float, offset: int, first: int, last: int) -> float:
    # The kernel's evaporation of one robot's value over cycles first..last.
    for cycle in range(first, last + 1):
        if cycle % 7 == offset:
            value = value / 2.0
    return value


@given(
    t=st.integers(1, 40),
    receiver=st.integers(0, 6),
    source=st.integers(0, 6),
    value=st.floats(0.0, 1e6),
)
def test_a_phased_value_escapes_no_evaporation(
    t: int, receiver: int, source: int, value: float
) -> None:
    # From cycle t on, the value the receiver took is never above what it would have been had it
    # stayed with its source, and never more than one evaporation below it; the inherited value
    # as it is escapes an evaporation for some cycles wherever the receiver evaporates later.
    # t_evap = 7, evaporation 2, float arithmetic; the robots' phases are receiver and source.
    taken = evaporated_to_phase(value, t, receiver, source, 7, 2.0, False)
    escaped = False
    for until in range(t, t + 15):
        kept = _evaporated(taken, receiver, t + 1, until)
        stayed = _evaporated(value, source, t + 1, until)
        assert stayed / 2.0 <= kept <= stayed
        escaped |= _evaporated(value, receiver, t + 1, until) > stayed
    receiver_later = (t - receiver) % 7 < (t - source) % 7
    assert escaped == (receiver_later and value > 0.0)


def test_the_phased_value_is_the_inherited_one_under_the_clock() -> None:
    clock = Settings(robots=10, cycles=3000, parents=3, reproduction_fitness="inherit")
    phased = clock.model_copy(update={"reproduction_fitness": "inherit_phased"})
    assert run_digest(run_simulation(phased, 5)) == run_digest(run_simulation(clock, 5))


def test_under_encounter_robots_inherit_their_parents_value_evaporated_to_their_phase() -> None:
    inherited = ENCOUNTER.model_copy(
        update={"recombination": "cross", "cycles": 8000, "reproduction_fitness": "inherit"}
    )
    phased = inherited.model_copy(update={"reproduction_fitness": "inherit_phased"})
    assert run_digest(run_simulation(phased, 3)) != run_digest(run_simulation(inherited, 3))
