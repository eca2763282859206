"""The coordinator for real: worker processes, failures, Ctrl-C, kill -9, two coordinators, dask.

Every fault test compares its database with an uninterrupted run of the same file, bit for bit.
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.engine.evolution import run_simulation
from marbctl.engine.settings import Settings
from marbctl.experiment import ExperimentFile, parse_experiment
from marbctl.runner import RunnerOptions, run_experiment
from marbctl.store.models import CoordinatorModel
from marbctl.store.storage import Storage, utcnow
from marbctl.worker import RunTask, execute_run

ROOT = Path(__file__).resolve().parent.parent

# 16 runs of 4 robots x 50,000 cycles: about 0.1 s each, long enough to interrupt mid-way.
FAULTS = """\
name = "faults"
seeds = 4
base_seed = 11

[settings]
robots = 4
cycles = 50000
record_interval = 10000

[grid]
memory_genome = [true, false]
parents = [2, 3]
"""

RUNS = 16
RECORDS = 5


def write(tmp_path: Path, text: str = FAULTS, name: str = "faults.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def file_of(text: str = FAULTS) -> ExperimentFile:
    return ExperimentFile(Path("faults.toml"), text, parse_experiment(text))


def dump(db: Path) -> dict[tuple[int, int], tuple[Any, ...]]:
    """Everything a run produced, by (cell, replicate); no ids, timestamps or hosts."""
    connection = sqlite3.connect(db)
    out = {}
    runs = connection.execute(
        "SELECT run_id, cell, replicate, seed, status, successful_robots, robots, mean_fitness, "
        "successful, settings_json FROM runs"
    ).fetchall()
    for run_id, cell, replicate, *values in runs:
        snapshots = connection.execute(
            "SELECT * FROM snapshots WHERE run_id = ? ORDER BY cycle, robot", (run_id,)
        ).fetchall()
        automata = connection.execute(
            "SELECT robot, kind, automaton_json, fitness FROM automata WHERE run_id = ? "
            "ORDER BY robot, kind",
            (run_id,),
        ).fetchall()
        out[(cell, replicate)] = (*values, [row[1:] for row in snapshots], automata)
    connection.close()
    return out


def rows(db: Path, query: str) -> list[tuple[Any, ...]]:
    connection = sqlite3.connect(db, timeout=30)
    try:
        return connection.execute(query).fetchall()
    finally:
        connection.close()


def statuses(db: Path) -> dict[str, int]:
    try:
        return dict(rows(db, "SELECT status, COUNT(*) FROM runs GROUP BY status"))
    except sqlite3.OperationalError:  # not created yet
        return {}


def wait_for(
    process: subprocess.Popen[str], condition: Callable[[], bool], timeout: float = 120.0
) -> None:
    """Poll until ``condition`` holds while ``process`` still runs."""
    deadline = time.monotonic() + timeout
    while not condition():
        if process.poll() is not None:
            raise AssertionError(f"the coordinator ended first: {process.communicate()}")
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        time.sleep(0.02)


def started(db: Path, finished: int) -> Callable[[], bool]:
    """True once ``finished`` runs are finished and at least four are not."""

    def condition() -> bool:
        counts = statuses(db)
        return counts.get("finished", 0) >= finished and RUNS - counts.get("finished", 0) >= 4

    return condition


def start(path: Path, db: Path, *extra: str, **kwargs: Any) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "marbctl", "run", str(path), "--db", str(db), *extra],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        **kwargs,
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[int, int], tuple[Any, ...]]:
    """The fault experiment run once without interruption, in this process."""
    db = tmp_path_factory.mktemp("reference") / "reference.db"
    with Storage(db) as storage:
        summary = run_experiment(file_of(), storage, RunnerOptions(workers=2))
    assert summary.finished == RUNS
    return dump(db)


def assert_complete_and_equal(db: Path, reference: dict[tuple[int, int], tuple[Any, ...]]) -> None:
    assert statuses(db) == {"finished": RUNS}
    assert rows(db, "SELECT COUNT(*) FROM snapshots") == [(RUNS * 4 * RECORDS,)]
    assert dump(db) == reference


def test_every_run_is_stored_with_provenance_and_a_rerun_is_a_no_op(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    db = tmp_path / "marb.db"
    with Storage(db) as storage:
        first = run_experiment(file_of(), storage, RunnerOptions(workers=1))
        again = run_experiment(file_of(), storage, RunnerOptions(workers=1))
    assert (first.new, first.finished, first.failed) == (True, RUNS, 0)
    assert (again.new, again.executed) == (False, 0)
    assert again.counts["finished"] == RUNS
    assert_complete_and_equal(db, reference)  # one worker or two: the same results
    (row,) = rows(
        db,
        "SELECT DISTINCT marbctl_version, host, python_version, numpy_version, "
        "numba_version, attempts FROM runs",
    )
    assert row[0] == "0.1.0" and all(row[:5]) and row[5] == 1
    assert rows(
        db, "SELECT COUNT(*) FROM automata WHERE kind = 'final' AND behaviour_group IS NOT NULL"
    ) == [(RUNS * 4,)]


def test_a_stored_run_equals_the_engines_result_bit_for_bit(tmp_path: Path) -> None:
    text = (
        FAULTS.replace("seeds = 4", "seeds = 1")
        .replace("cycles = 50000", "cycles = 3000")
        .replace("record_interval = 10000", "record_interval = 1000")
    )
    db = tmp_path / "marb.db"
    with Storage(db) as storage:
        run_experiment(file_of(text), storage, RunnerOptions(workers=1))
        record = storage.runs(storage.get_experiment("faults").experiment_id)[3]
        stored = storage.snapshots(record.run_id)
        automata = storage.automata(record.run_id, "final")
    result = run_simulation(Settings(**record.settings), record.seed)
    assert stored.tobytes() == result.snapshots.tobytes()
    assert [json.loads(a.automaton_json) for a in automata] == [g.to_json() for g in result.genomes]
    assert [a.fitness for a in automata] == [float(f) for f in result.fitness]
    assert record.successful_robots == result.successful_robots
    assert record.mean_fitness == result.mean_fitness


def test_the_worker_entry_point_returns_a_traceback_instead_of_raising() -> None:
    settings = Settings(robots=2, cycles=10, field="/nonexistent/field.toml").model_dump()
    outcome = execute_run(RunTask(1, settings, 5))
    assert outcome.data is None
    assert outcome.error is not None and outcome.error.startswith("Traceback")
    assert "FieldError" in outcome.error
    ok = execute_run(RunTask(2, Settings(robots=2, cycles=10).model_dump(), 5))
    assert ok.error is None and ok.data is not None and ok.data.robots == 2


def test_a_failing_run_is_marked_failed_and_the_others_go_on(tmp_path: Path) -> None:
    text = FAULTS.replace("seeds = 4", "seeds = 2").replace(
        "parents = [2, 3]", 'field = ["empty", "/nonexistent/field.toml"]'
    )
    db = tmp_path / "marb.db"
    with Storage(db) as storage:
        summary = run_experiment(file_of(text), storage, RunnerOptions(workers=2))
        assert (summary.finished, summary.failed) == (4, 4)
        assert statuses(db) == {"finished": 4, "failed": 4}
        errors = rows(db, "SELECT error FROM runs WHERE status = 'failed'")
        assert all(e.startswith("Traceback") and "nonexistent" in e for (e,) in errors)
        assert rows(db, "SELECT COUNT(*) FROM runs WHERE status = 'failed' AND host IS NULL") == [
            (0,)
        ]
        again = run_experiment(file_of(text), storage, RunnerOptions(workers=2))
        assert again.executed == 0  # failed runs wait for retry_failed
        retried = run_experiment(file_of(text), storage, RunnerOptions(retry_failed=True))
        assert (retried.reset, retried.failed) == (4, 4)
    assert rows(db, "SELECT status, attempts, COUNT(*) FROM runs GROUP BY 1, 2 ORDER BY 1") == [
        ("failed", 2, 4),
        ("finished", 1, 4),
    ]


def resume(db: Path, workers: int = 2) -> Any:
    """Run the fault experiment again in this process, as the next ``marbctl run`` would."""
    with Storage(db) as storage:
        return run_experiment(file_of(), storage, RunnerOptions(workers=workers))


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_marks_runs_killed_and_a_rerun_completes_them(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]], signum: int
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    process = start(path, db, "--workers", "2")
    wait_for(process, started(db, 2))
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130
    assert "interrupted" in stderr and "Traceback" not in stderr
    counts = statuses(db)
    assert "running" not in counts and counts.get("killed", 0) >= 1
    assert rows(db, "SELECT COUNT(*) FROM coordinators WHERE stopped_at IS NULL") == [(0,)]
    summary = resume(db)
    assert summary.finished == RUNS - counts["finished"]
    assert_complete_and_equal(db, reference)


def test_after_kill_9_the_stale_runs_are_detected_and_run_again(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    # Its own session: SIGKILL to the whole group is a power cut for coordinator and workers.
    process = start(path, db, "--workers", "2", start_new_session=True)
    wait_for(process, started(db, 2))
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate(timeout=30)
    stale = statuses(db).get("running", 0)
    assert stale >= 1
    status = CliRunner().invoke(app, ["status", "--db", str(db)])
    assert f"faults: {stale} running runs belong to a coordinator that has stopped" in status.output
    summary = resume(db)
    assert summary.released == stale
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT COUNT(*) FROM runs WHERE attempts = 2") == [(stale,)]


def test_a_silent_coordinator_on_another_host_loses_its_runs(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    db = tmp_path / "marb.db"
    with Storage(db) as storage:
        record, _ = storage.register_experiment(file_of())
        silent = storage.add_coordinator("dask")
        storage.claim_runs(record.experiment_id, silent, 3)
        with storage._write() as session:
            row = session.get(CoordinatorModel, silent)
            assert row is not None
            row.host, row.heartbeat_at = "elsewhere", utcnow() - timedelta(minutes=10)
        summary = run_experiment(file_of(), storage, RunnerOptions(workers=2, stale_after_s=60))
    assert (summary.released, summary.finished) == (3, RUNS)
    assert_complete_and_equal(db, reference)


def test_two_coordinators_never_run_the_same_run(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    other = start(path, db, "--workers", "1")
    wait_for(other, lambda: statuses(db).get("running", 0) >= 1)
    # This process is the second coordinator, started while the first one works.
    summary = resume(db, workers=1)
    _, stderr = other.communicate(timeout=120)
    assert other.returncode == 0, stderr
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT DISTINCT attempts FROM runs") == [(1,)]
    by_coordinator = rows(db, "SELECT coordinator_id, COUNT(*) FROM runs GROUP BY 1")
    assert len(by_coordinator) == 2
    assert summary.finished in {count for _, count in by_coordinator}


def test_the_dask_executor_gives_the_same_results(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    distributed = pytest.importorskip("distributed")
    db = tmp_path / "marb.db"
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        Storage(db) as storage,
    ):
        options = RunnerOptions(executor="dask", scheduler=cluster.scheduler_address)
        summary = run_experiment(file_of(), storage, options)
    assert summary.finished == RUNS
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT DISTINCT executor FROM coordinators") == [("dask",)]


def test_snapshots_keep_nan_for_nothing_stored(tmp_path: Path) -> None:
    text = (
        FAULTS.replace("seeds = 4", "seeds = 1")
        .replace("cycles = 50000", "cycles = 1000")
        .replace("record_interval = 10000", "record_interval = 1000")
    )
    with Storage(tmp_path / "marb.db") as storage:
        run_experiment(file_of(text), storage, RunnerOptions(workers=1))
        runs = storage.runs(storage.get_experiment("faults").experiment_id)
        stored = np.concatenate([storage.snapshots(r.run_id)["stored_fitness"] for r in runs])
    result = run_simulation(Settings(**runs[0].settings), runs[0].seed)
    assert np.isnan(stored).any() == np.isnan(result.snapshots["stored_fitness"]).any()


class _InterruptAfterFirst:
    """A listener that presses Ctrl-C when the first run is stored."""

    def stage(self, text: str) -> None:
        pass

    def begin(self, to_run: int, total: int, finished: int) -> None:
        pass

    def run_done(self, run: Any, status: str, duration_s: float) -> None:
        raise KeyboardInterrupt


def test_interrupting_a_dask_run_kills_what_it_holds(
    tmp_path: Path, reference: dict[tuple[int, int], tuple[Any, ...]]
) -> None:
    distributed = pytest.importorskip("distributed")
    db = tmp_path / "marb.db"
    with (
        distributed.LocalCluster(
            n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None
        ) as cluster,
        Storage(db) as storage,
    ):
        options = RunnerOptions(executor="dask", scheduler=cluster.scheduler_address)
        summary = run_experiment(file_of(), storage, options, _InterruptAfterFirst())
        assert summary.interrupted and summary.killed >= 1
        assert "running" not in statuses(db)
        resumed = run_experiment(file_of(), storage, options)
    assert resumed.finished == RUNS - summary.counts["finished"]
    assert_complete_and_equal(db, reference)


def test_the_worker_entry_point_runs_under_spawn() -> None:
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    task = RunTask(7, Settings(robots=2, cycles=200, record_interval=100).model_dump(), 3)
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as executor:
        outcome = executor.submit(execute_run, task).result(timeout=120)
    direct = execute_run(task)
    assert outcome.run_id == 7 and outcome.data is not None and direct.data is not None
    assert outcome.data.snapshots.tobytes() == direct.data.snapshots.tobytes()
    assert outcome.data.automata == direct.data.automata
