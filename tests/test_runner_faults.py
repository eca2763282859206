"""Faults the coordinator survives by being run again: dead workers, kill -9, a full disk, races.

Real processes and real signals, each database compared with an uninterrupted run of the same
file bit for bit (the reference run and the functions that compare are tests/test_runner.py's).
"""

from __future__ import annotations

import contextlib
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from sqlalchemy import event
from typer.testing import CliRunner

from marbctl.cli import app
from marbctl.runner import MAX_WORKER_DEATHS, RunnerOptions, run_experiment
from marbctl.store import storage as storage_module
from marbctl.store.storage import Storage
from marbctl.worker import RunOutcome, RunTask, execute_run
from tests.test_runner import (
    FAULTS,
    ROOT,
    RUNS,
    assert_complete_and_equal,
    file_of,
    reference,
    rows,
    start,
    started,
    statuses,
    wait_for,
    write,
)

__all__ = ["reference"]  # the module-scoped fixture, shared with tests/test_runner.py

Reference = dict[tuple[int, int], tuple[Any, ...]]


def gone(process: psutil.Process) -> bool:
    try:
        return process.status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def workers_of(coordinator: int) -> list[psutil.Process]:
    """The coordinator's pool workers: the fork server's children (none once it has ended)."""
    workers = []
    try:
        family = psutil.Process(coordinator).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    for child in family:
        try:
            if child.ppid() != coordinator:
                workers.append(child)
        except psutil.NoSuchProcess:
            continue  # a worker that has just ended
    return workers


def test_kill_9_of_the_coordinator_ends_its_fork_server_and_workers(
    tmp_path: Path, reference: Reference
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    process = start(path, db, "--workers", "2", start_new_session=True)
    wait_for(process, started(db, 2))
    family = psutil.Process(process.pid).children(recursive=True)
    assert len(workers_of(process.pid)) == 2 and len(family) >= 3  # + fork server, tracker
    try:
        process.kill()
        process.communicate(timeout=30)
        _, alive = psutil.wait_procs(family, timeout=30)
        assert [p for p in alive if not gone(p)] == []
    finally:
        for orphan in family:
            if not gone(orphan):
                orphan.kill()
    with Storage(db) as storage:
        summary = run_experiment(file_of(), storage, RunnerOptions(workers=2))
    assert summary.released >= 1
    assert_complete_and_equal(db, reference)


def test_a_worker_killed_from_outside_is_replaced_and_the_command_completes(
    tmp_path: Path, reference: Reference
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    process = start(path, db, "--workers", "2")
    wait_for(process, started(db, 2))
    victim = workers_of(process.pid)[0]
    victim.send_signal(signal.SIGKILL)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert "a worker process died" in stderr and "Traceback" not in stderr
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT COUNT(*) FROM runs WHERE attempts = 2")[0][0] >= 1
    assert rows(db, "SELECT COUNT(*) FROM runs WHERE error IS NOT NULL") == [(0,)]


def test_a_run_whose_worker_always_dies_fails_after_a_bounded_number_of_tries(
    tmp_path: Path,
) -> None:
    one_run = FAULTS.replace("seeds = 4", "seeds = 1").replace("cycles = 50000", "cycles = 400000")
    path, db = write(tmp_path, one_run.split("[grid]")[0]), tmp_path / "marb.db"
    process = start(path, db, "--workers", "1")
    killed: set[int] = set()
    while process.poll() is None and len(killed) <= MAX_WORKER_DEATHS:
        for worker in workers_of(process.pid):
            if worker.pid not in killed and not gone(worker):
                with contextlib.suppress(psutil.NoSuchProcess):
                    worker.send_signal(signal.SIGKILL)
                    killed.add(worker.pid)
        time.sleep(0.02)
    _, stderr = process.communicate(timeout=120)
    # A worker the pool starts after the run has failed carries no run and may be killed too; the
    # bound is the run's own count of attempts.
    assert len(killed) >= MAX_WORKER_DEATHS
    assert process.returncode == 1 and "1 runs failed" in stderr, stderr
    ((status, attempts, error),) = rows(db, "SELECT status, attempts, error FROM runs")
    assert (status, attempts) == ("failed", MAX_WORKER_DEATHS)
    assert f"its worker process died {MAX_WORKER_DEATHS} times" in error


def half_sent_result() -> None:
    """Runs in a pool worker: write a third of a result message, then die as if killed."""
    frame = sys._getframe()
    while frame.f_code.co_name != "_process_worker":
        frame = frame.f_back  # type: ignore[assignment]
    writer = frame.f_locals["result_queue"]._writer
    writer._send(struct.pack("!i", 3000) + bytes(1000))
    os.kill(os.getpid(), signal.SIGKILL)


def dies_mid_result_once(task: RunTask) -> RunOutcome:
    """execute_run, except that the first call in a test sends half its result and dies."""
    marker = Path(os.environ["MARBCTL_TEST_MARKER"])
    try:
        marker.touch(exist_ok=False)
    except FileExistsError:
        return execute_run(task)
    half_sent_result()
    raise AssertionError("unreachable: the worker is dead")


def test_a_worker_killed_while_sending_its_result_is_replaced_and_the_study_completes(
    tmp_path: Path, reference: Reference
) -> None:
    # The pool's own thread waits for the rest of the message and never reports the death.
    script = textwrap.dedent(
        """
        import sys
        import marbctl.runner
        from tests.test_runner import file_of
        from tests.test_runner_faults import dies_mid_result_once
        from marbctl.store.storage import Storage

        marbctl.runner.execute_run = dies_mid_result_once
        with Storage(sys.argv[1]) as storage:
            summary = marbctl.runner.run_experiment(
                file_of(), storage, marbctl.runner.RunnerOptions(workers=1)
            )
        print(summary.finished, summary.failed)
        """
    )
    db, marker = tmp_path / "marb.db", tmp_path / "died"
    done = subprocess.run(
        [sys.executable, "-c", script, str(db)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=300,
        env=dict(os.environ, MARBCTL_TEST_MARKER=str(marker)),
    )
    assert done.returncode == 0, done.stderr
    assert marker.exists() and done.stdout.split() == [str(RUNS), "0"]
    assert_complete_and_equal(db, reference)


def test_stopping_a_pool_whose_worker_died_mid_result_does_not_hang(tmp_path: Path) -> None:
    # The coordinator's exit used to wait forever for the rest of the message.
    script = textwrap.dedent(
        """
        import time
        from marbctl.runner import _local_pool
        from tests.test_runner_faults import half_sent_result

        pool = _local_pool(1)
        future = pool.executor.submit(half_sent_result)
        (worker,) = pool.executor._processes.values()
        worker.join(60)
        time.sleep(0.5)  # the manager thread is now waiting in recv for 2,000 more bytes
        pool.stop()
        print("stopped", worker.exitcode)
        """
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["stopped", str(-signal.SIGKILL)]


def test_a_full_disk_stops_the_run_with_one_line_and_a_rerun_completes(
    tmp_path: Path, reference: Reference, monkeypatch: pytest.MonkeyPatch
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    real_engine = storage_module.make_engine

    def small_disk(file: Path) -> Any:
        engine = real_engine(file)

        @event.listens_for(engine, "connect")
        def _limit(dbapi_connection: Any, _record: Any) -> None:
            pages = dbapi_connection.execute("PRAGMA page_count").fetchone()[0]
            dbapi_connection.execute(f"PRAGMA max_page_count = {pages + 6}")

        return engine

    monkeypatch.setattr(storage_module, "make_engine", small_disk)
    full = CliRunner().invoke(app, ["run", str(path), "--db", str(db), "--workers", "2"])
    assert full.exit_code == 1, full.output
    assert "Traceback" not in full.output
    (line,) = [line for line in full.output.splitlines() if line.startswith("error: ")]
    assert line.startswith(f"error: {db}: database or disk is full; free disk space, then run")
    stored = statuses(db)
    assert 0 < stored.get("finished", 0) < RUNS
    monkeypatch.setattr(storage_module, "make_engine", real_engine)
    again = CliRunner().invoke(app, ["run", str(path), "--db", str(db), "--workers", "2"])
    assert again.exit_code == 0, again.output
    assert_complete_and_equal(db, reference)


def test_two_coordinators_creating_one_new_database_both_succeed(
    tmp_path: Path, reference: Reference
) -> None:
    path, db = write(tmp_path), tmp_path / "marb.db"
    first, second = (start(path, db, "--workers", "1") for _ in range(2))
    for process in (first, second):
        _, stderr = process.communicate(timeout=180)
        assert process.returncode == 0, stderr
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT DISTINCT attempts FROM runs") == [(1,)]


def test_a_grown_study_equals_the_study_run_at_once(tmp_path: Path, reference: Reference) -> None:
    db = tmp_path / "marb.db"
    with Storage(db) as storage:
        half = run_experiment(
            file_of(FAULTS.replace("seeds = 4", "seeds = 2")), storage, RunnerOptions(workers=2)
        )
        grown = run_experiment(file_of(), storage, RunnerOptions(workers=2))
        again = run_experiment(file_of(), storage, RunnerOptions(workers=2))
    assert (half.finished, grown.new, grown.added, grown.finished) == (RUNS // 2, False, 8, 8)
    assert again.executed == 0
    assert_complete_and_equal(db, reference)
    assert rows(db, "SELECT seeds FROM experiments") == [(4,)]
