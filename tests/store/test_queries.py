"""The read-only queries, against the snapshots and automata they aggregate."""

from __future__ import annotations

import dataclasses
import sqlite3
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from marbctl.report.groups import window_counts
from marbctl.store.queries import Activity, _query, behaviour_group_counts, window_activity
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


def test_behaviour_group_counts_are_the_stored_groups(tiny_db: Path) -> None:
    with Storage(tiny_db, create=False) as storage:
        counts = behaviour_group_counts(storage, 1)
        runs = storage.runs(1)
        assert sorted(counts) == sorted(r.run_id for r in runs)
        for run in runs:
            stored = Counter(a.behaviour_group for a in storage.automata(run.run_id, "final"))
            assert counts[run.run_id] == dict(stored) and sum(stored.values()) == run.robots


def test_runs_without_stored_groups_or_results_are_left_out(storage: Storage) -> None:
    def make(index: int) -> RunData | None:
        if index == 0:
            return None  # still running
        data = run_data(seed=index)
        if index == 1:  # stored before the groups were
            automata = tuple((r, k, j, f, None) for r, k, j, f, _ in data.automata)
            data = dataclasses.replace(data, automata=automata)
        return data

    experiment_id = finish_all(storage, make)
    run_ids = [r.run_id for r in storage.runs(experiment_id)]
    counts = behaviour_group_counts(storage, experiment_id)
    assert sorted(counts) == run_ids[2:]
    assert all(c == {"trivial": 3} for c in counts.values())
    assert sorted(window_activity(storage, experiment_id, 1000)) == run_ids[1:]


def test_the_queries_cannot_write(storage: Storage) -> None:
    # A report may read a database that a study is filling: its connection is read-only.
    with pytest.raises(sqlite3.OperationalError, match="readonly"):
        _query(storage, "CREATE TABLE scratch (a INTEGER)", ())
