"""The read-only queries, against the snapshots and automata they aggregate."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from marbctl.report.groups import window_counts
from marbctl.store.queries import (
    Activity,
    PositiveRecords,
    _query,
    positive_records,
    window_activity,
)
from marbctl.store.storage import RunData, Storage
from tests.cli.tiny_study import tiny_database
from tests.store.conftest import experiment_file, run_data


@pytest.fixture(scope="session")
def tiny_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_database(tmp_path_factory)


def finish_all(storage: Storage, make: object) -> int:
    """Register the small experiment and finish its runs with ``make(index) -> RunData``."""
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    for index, run in enumerate(storage.claim_runs(record.experiment_id, me, 100)):
        data = make(index)  # type: ignore[operator]
        if data is not None:
            assert storage.finish_run(run.run_id, me, data)
    return record.experiment_id


@pytest.mark.parametrize("window", [1000, 1200, 10_000])
def test_window_activity_agrees_with_the_snapshots(tiny_db: Path, window: int) -> None:
    # The exploit guard's one SQL statement against the per-robot windows the behaviour groups
    # use: 1200 is no multiple of the record interval (500), 10,000 is longer than the runs.
    with Storage(tiny_db, create=False) as storage:
        activity = window_activity(storage, 1, window)
        runs = [r for r in storage.runs(1) if r.status == "finished"]
        assert sorted(activity) == sorted(r.run_id for r in runs)
        for run in runs:
            snapshots = storage.snapshots(run.run_id)
            counts = window_counts(snapshots, run.robots or 0, window)
            assert activity[run.run_id] == Activity(
                robot_cycles=sum(c.cycles for c in counts),
                moving_cycles=sum(c.moving_cycles for c in counts),
                collisions=sum(c.collisions for c in counts),
                blocked_cycles=blocked_in_window(snapshots, window),
            )


def blocked_in_window(snapshots: np.ndarray, window: int) -> int:
    """Blocked cycles of all robots between the last record and the latest one at least
    ``window`` cycles before it (the run's start where there is none), from the array."""
    cycles = np.unique(snapshots["cycle"])
    stop = cycles[-1]
    earlier = cycles[cycles <= stop - window]
    end = snapshots[snapshots["cycle"] == stop]["blocked_cycles"].sum()
    start = (
        snapshots[snapshots["cycle"] == earlier[-1]]["blocked_cycles"].sum() if len(earlier) else 0
    )
    return int(end - start)


def test_runs_without_results_are_left_out(storage: Storage) -> None:
    def make(index: int) -> RunData | None:
        return None if index == 0 else run_data(seed=index)  # run 0 still running

    experiment_id = finish_all(storage, make)
    run_ids = [r.run_id for r in storage.runs(experiment_id)]
    assert sorted(window_activity(storage, experiment_id, 1000)) == run_ids[1:]


def test_the_queries_cannot_write(storage: Storage) -> None:
    # A report may read a database that a study is filling: its connection is read-only.
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        _query(storage, "CREATE TABLE scratch (a INTEGER)", ())


def with_fitness(data: RunData, fitness: list[list[int]]) -> RunData:
    """``data`` with each record's fitness per robot replaced (and the final automata's)."""
    snapshots = data.snapshots.copy()
    snapshots["fitness"] = np.array(fitness).ravel()
    final = fitness[-1]
    automata = tuple(
        (robot, kind, text, float(final[robot]) if kind == "final" else f, group)
        for robot, kind, text, f, group in data.automata
    )
    positive = sum(f > 0 for f in final)
    return dataclasses.replace(
        data,
        snapshots=snapshots,
        automata=automata,
        successful_robots=positive,
        successful=positive > 0,
    )


#: Three robots over three records (cycles 1000, 2000, 3000): never positive, positive at the
#: second record only (found and lost), positive from the second record on, and so on.
FITNESS = [
    [[0, -1, 0], [-2, 0, -1], [0, 0, -3]],
    [[0, 0, 0], [0, 4, 0], [0, 0, -1]],
    [[0, 0, 0], [0, 4, 0], [2, 0, -1]],
    [[1, 0, 0], [0, 0, 0], [0, 0, 3]],
]


def finish_hand_made(storage: Storage) -> int:
    """A study of one run per FITNESS entry, its records' fitness as given; the rest unrun."""

    def make(index: int) -> RunData | None:
        if index >= len(FITNESS):
            return None
        return with_fitness(run_data(records=3, seed=index), FITNESS[index])

    return finish_all(storage, make)


def test_positive_records_give_the_first_and_last_cycle_with_a_positive_robot(
    storage: Storage,
) -> None:
    experiment_id = finish_hand_made(storage)
    run_ids = [r.run_id for r in storage.runs(experiment_id)]
    records = positive_records(storage, experiment_id)
    assert [records[i] for i in run_ids[:4]] == [
        PositiveRecords(None, None, 3000),
        PositiveRecords(2000, 2000, 3000),
        PositiveRecords(2000, 3000, 3000),
        PositiveRecords(1000, 3000, 3000),
    ]
    assert sorted(records) == run_ids[:4]  # the unfinished runs have none


def test_positive_records_agree_with_the_snapshots(storage: Storage) -> None:
    # Random fitness in -20..19 for three robots over five records.
    experiment_id = finish_all(storage, lambda index: run_data(records=5, seed=index))
    records = positive_records(storage, experiment_id)
    assert records and all(r.first is not None for r in records.values())
    for run in storage.runs(experiment_id):
        snapshots = storage.snapshots(run.run_id)
        positive = snapshots["cycle"][snapshots["fitness"] > 0]
        assert records[run.run_id] == PositiveRecords(
            int(positive.min()), int(positive.max()), int(snapshots["cycle"].max())
        )


def test_runs_that_never_had_a_positive_robot(tiny_db: Path) -> None:
    # The tiny study's 2,000 cycles are too short for any positive robot.
    with Storage(tiny_db, create=False) as storage:
        records = positive_records(storage, 1)
        assert len(records) == 16
        assert set(records.values()) == {PositiveRecords(None, None, 2000)}


def test_the_successful_robots_window_counts_only_robots_with_final_fitness_above_zero(
    storage: Storage,
) -> None:
    experiment_id = finish_hand_made(storage)
    every = window_activity(storage, experiment_id, 1000)
    good = window_activity(storage, experiment_id, 1000, successful_only=True)
    run_ids = [r.run_id for r in storage.runs(experiment_id)]
    # Runs 0 and 1 end without a positive robot; run 2 with robot 0, run 3 with robot 2.
    assert sorted(good) == run_ids[2:4]
    for run_id, robot in ((run_ids[2], 0), (run_ids[3], 2)):
        snapshots = storage.snapshots(run_id)
        end = snapshots[(snapshots["cycle"] == 3000) & (snapshots["robot"] == robot)][0]
        start = snapshots[(snapshots["cycle"] == 2000) & (snapshots["robot"] == robot)][0]
        assert good[run_id] == Activity(
            1000,
            int(end["moving_cycles"] - start["moving_cycles"]),
            int(end["collisions"] - start["collisions"]),
            int(end["blocked_cycles"] - start["blocked_cycles"]),
        )
        assert every[run_id].robot_cycles == 3000
