"""The storage API: registration, claiming, storing, faults, views and connection settings."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
import threading
import tracemalloc
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from sqlalchemy import event as sqlalchemy_event
from sqlalchemy import text
from sqlalchemy.exc import IntegrityError

from marbctl.engine.evolution import run_simulation
from marbctl.engine.settings import Settings
from marbctl.store import connection as connection_module
from marbctl.store import storage as storage_module
from marbctl.store.migration import NotAStoreError
from marbctl.store.models import CoordinatorModel
from marbctl.store.storage import (
    DatabaseFileError,
    ExperimentChangedError,
    ExperimentNotFoundError,
    RunNotFoundError,
    Storage,
    utcnow,
)
from marbctl.worker import run_data_from_result
from tests.store.conftest import PROVENANCE, SMALL_TEXT, experiment_file, run_data


def test_register_creates_every_run_pending_with_typed_columns(storage: Storage) -> None:
    record, new = storage.register_experiment(experiment_file())
    assert new
    assert record.name == "small"
    assert record.file_text == SMALL_TEXT
    assert record.grid == {"memory_genome": [True, False], "parents": [1, 4]}
    assert record.settings["robots"] == 3 and record.settings["task"] == "collision_avoidance"
    runs = storage.runs(record.experiment_id)
    assert len(runs) == 8
    assert {r.status for r in runs} == {"pending"}
    first = runs[0]
    assert (first.cell, first.replicate) == (0, 0)
    assert first.memory_genome is True and first.parents == 1
    assert first.cell_values == {"memory_genome": True, "parents": 1}
    assert first.settings["cycles"] == 2000
    expected = {(r.cell.index, r.replicate): r.seed for r in experiment_file().experiment.runs()}
    assert {(r.cell, r.replicate): r.seed for r in runs} == expected


def test_registering_again_is_idempotent(storage: Storage) -> None:
    first, _ = storage.register_experiment(experiment_file())
    again, new = storage.register_experiment(experiment_file("# edited\n" + SMALL_TEXT))
    assert not new
    assert again.experiment_id == first.experiment_id
    assert len(storage.runs(first.experiment_id)) == 8


def test_a_changed_definition_is_refused_with_how_to_proceed(storage: Storage) -> None:
    storage.register_experiment(experiment_file())
    changed = experiment_file(SMALL_TEXT.replace("seeds = 2", "seeds = 1"), "other.toml")
    with pytest.raises(ExperimentChangedError) as caught:
        storage.register_experiment(changed)
    message = str(caught.value)
    assert "'small'" in message and "seeds 2 -> 1, fewer" in message and "other.toml" in message
    assert "new `name`" in message and "--db" in message
    more_and_other = SMALL_TEXT.replace("seeds = 2", "seeds = 3").replace("[1, 4]", "[1, 5]")
    with pytest.raises(ExperimentChangedError, match=r"seeds 2 -> 3, \[grid\] changed"):
        storage.register_experiment(experiment_file(more_and_other))
    assert len(storage.runs(storage.get_experiment("small").experiment_id)) == 8


def test_a_study_grows_by_seeds_and_its_runs_stay_as_they_were(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    (claimed,) = storage.claim_runs(record.experiment_id, me, 1)
    assert storage.finish_run(claimed.run_id, me, run_data())
    before = storage.runs(record.experiment_id)
    grown_file = experiment_file(SMALL_TEXT.replace("seeds = 2", "seeds = 3"), "grown.toml")
    grown, new = storage.register_experiment(grown_file)
    assert not new and grown.experiment_id == record.experiment_id
    assert (grown.seeds, grown.file_path) == (3, "grown.toml")
    assert grown.fingerprint == grown_file.experiment.fingerprint() != record.fingerprint
    after = storage.runs(record.experiment_id)
    assert after[: len(before)] == before  # ids, seeds, statuses and results untouched
    added = after[len(before) :]
    assert [(r.cell, r.replicate, r.status) for r in added] == [
        (cell, 2, "pending") for cell in range(4)
    ]
    expected = {(r.cell.index, r.replicate): r.seed for r in grown_file.experiment.runs()}
    assert {(r.cell, r.replicate): r.seed for r in after} == expected
    assert storage.register_experiment(grown_file)[1] is False
    assert len(storage.runs(record.experiment_id)) == 12
    with pytest.raises(ExperimentChangedError, match="seeds 3 -> 2, fewer"):
        storage.register_experiment(experiment_file())


def test_lookups_of_missing_things_raise(storage: Storage) -> None:
    with pytest.raises(ExperimentNotFoundError, match="no experiment 'nope'"):
        storage.get_experiment("nope")
    with pytest.raises(RunNotFoundError, match="no run 99"):
        storage.get_run(99)


def test_claims_are_exclusive_and_in_run_order(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    a = storage.add_coordinator("local")
    b = storage.add_coordinator("local")
    first = storage.claim_runs(record.experiment_id, a, 3)
    second = storage.claim_runs(record.experiment_id, b, 10)
    assert [r.run_id for r in first] == [1, 2, 3]
    assert [r.run_id for r in second] == [4, 5, 6, 7, 8]
    assert storage.claim_runs(record.experiment_id, a, 10) == []
    assert all(r.status == "running" and r.attempts == 1 for r in first + second)
    assert {r.coordinator_id for r in second} == {b}


def test_concurrent_claims_from_threads_never_overlap(db_path: Path) -> None:
    text_ = SMALL_TEXT.replace("seeds = 2", "seeds = 25")
    with Storage(db_path) as setup:
        record, _ = setup.register_experiment(experiment_file(text_))
    claimed: list[list[int]] = []

    def claim() -> None:
        with Storage(db_path) as store:
            me = store.add_coordinator("local")
            mine: list[int] = []
            while runs := store.claim_runs(record.experiment_id, me, 3):
                mine.extend(r.run_id for r in runs)
            claimed.append(mine)

    threads = [threading.Thread(target=claim) for _ in range(4)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    every = [run for mine in claimed for run in mine]
    assert sorted(every) == list(range(1, 101))


def test_a_finished_run_round_trips(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    run = storage.claim_runs(record.experiment_id, me, 1)[0]
    data = run_data(seed=5)
    assert storage.finish_run(run.run_id, me, data)
    stored = storage.get_run(run.run_id)
    assert stored.status == "finished" and stored.duration_s == 0.25
    assert stored.successful_robots == data.successful_robots
    assert stored.mean_fitness == data.mean_fitness and stored.successful == data.successful
    back = storage.snapshots(run.run_id)
    assert back.dtype == data.snapshots.dtype
    for name in data.snapshots.dtype.names or ():
        np.testing.assert_array_equal(back[name], data.snapshots[name])  # NaN == NaN here
    assert np.isnan(back["stored_fitness"][0])
    assert (stored.matings, stored.genome_bytes, stored.successful_genome_bytes) == (
        data.matings,
        data.genome_bytes,
        data.successful_genome_bytes,
    )
    automata = storage.automata(run.run_id)
    assert len(automata) == 4
    assert [(a.robot, a.kind) for a in automata][:2] == [(0, "final"), (0, "memory")]
    assert automata[0].automaton().states == ()
    assert (automata[0].behaviour_group, automata[1].behaviour_group) == ("trivial", None)
    assert [a.robot for a in storage.automata(run.run_id, "memory")] == [0]
    assert storage.provenance(run.run_id) == PROVENANCE
    assert storage.provenance(run.run_id + 1) is None  # still pending


@pytest.mark.parametrize("mating", ["clock", "encounter"])
def test_an_engine_runs_genome_traffic_round_trips(storage: Storage, mating: str) -> None:
    settings = Settings(
        robots=6,
        cycles=1500,
        record_interval=500,
        parents=3,
        recombination="cross",
        mating=mating,
        mating_range=400.0,
    )
    result = run_simulation(settings, 4)
    assert result.matings.sum() > 0 and result.genome_bytes.sum() > 0
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    run = storage.claim_runs(record.experiment_id, me, 1)[0]
    assert storage.finish_run(run.run_id, me, run_data_from_result(result, 1.0, PROVENANCE))
    back = storage.snapshots(run.run_id)
    for name in ("matings", "genome_bytes"):
        np.testing.assert_array_equal(back[name], result.snapshots[name])
    # The last record is at the last cycle, so it holds the run's totals.
    np.testing.assert_array_equal(back["matings"][-6:], result.matings)
    np.testing.assert_array_equal(back["genome_bytes"][-6:], result.genome_bytes)
    stored = storage.get_run(run.run_id)
    assert stored.matings == result.matings.sum()
    assert stored.genome_bytes == result.genome_bytes.sum()
    assert stored.successful_genome_bytes == result.genome_bytes[result.fitness > 0].sum()


def test_finish_and_fail_need_the_run_to_be_held(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    other = storage.add_coordinator("local")
    run = storage.claim_runs(record.experiment_id, me, 1)[0]
    assert not storage.finish_run(run.run_id, other, run_data())
    assert not storage.fail_run(run.run_id, other, "x", None, None)
    assert storage.finish_run(run.run_id, me, run_data())
    assert not storage.finish_run(run.run_id, me, run_data())  # no duplicate rows
    assert len(storage.snapshots(run.run_id)) == 6


def test_failed_killed_and_retried_runs(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    runs = storage.claim_runs(record.experiment_id, me, 3)
    assert storage.fail_run(
        runs[0].run_id, me, "Traceback (most recent call last): ...", 1.5, PROVENANCE
    )
    assert storage.kill_runs(me) == 2
    failed = storage.get_run(runs[0].run_id)
    assert failed.status == "failed" and failed.error.startswith("Traceback")
    assert storage.status_counts(record.experiment_id) == {
        "pending": 5,
        "running": 0,
        "finished": 0,
        "failed": 1,
        "killed": 2,
    }
    # Killed runs are claimed again; failed ones only after a reset.
    again = storage.claim_runs(record.experiment_id, me, 10)
    assert runs[1].run_id in {r.run_id for r in again}
    assert runs[0].run_id not in {r.run_id for r in again}
    assert storage.reset_failed(record.experiment_id) == 1
    assert storage.get_run(runs[0].run_id).status == "pending"


def _set_heartbeat(storage: Storage, coordinator: str, age_s: float) -> None:
    with storage._write() as session:
        row = session.get(CoordinatorModel, coordinator)
        assert row is not None
        row.heartbeat_at = utcnow() - timedelta(seconds=age_s)


def test_stale_runs_of_a_silent_coordinator_are_released(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    silent = storage.add_coordinator("local")
    alive = storage.add_coordinator("local")
    storage.claim_runs(record.experiment_id, silent, 2)
    storage.claim_runs(record.experiment_id, alive, 2)
    _set_heartbeat(storage, silent, 120)
    assert [p.stale for p in storage.progress(stale_after_s=60)] == [2]
    assert storage.release_stale_runs(record.experiment_id, stale_after_s=60) == 2
    assert [p.stale for p in storage.progress(stale_after_s=60)] == [0]
    counts = storage.status_counts(record.experiment_id)
    assert counts["running"] == 2 and counts["pending"] == 6
    assert storage.release_stale_runs(record.experiment_id, stale_after_s=60) == 0


def test_runs_of_a_dead_local_process_are_released_at_once(storage: Storage) -> None:
    record, _ = storage.register_experiment(experiment_file())
    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    dead = storage.add_coordinator("local")
    with storage._write() as session:
        row = session.get(CoordinatorModel, dead)
        assert row is not None
        row.pid = int(gone.stdout)
    storage.claim_runs(record.experiment_id, dead, 3)
    assert storage.release_stale_runs(record.experiment_id, stale_after_s=3600) == 3


def test_views_answer_the_common_questions(storage: Storage, db_path: Path) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    runs = storage.claim_runs(record.experiment_id, me, 8)
    by_cell = {}
    for run in runs:
        data = run_data(seed=run.run_id)
        storage.finish_run(run.run_id, me, data)
        by_cell.setdefault(run.cell, []).append(data)
    shell = sqlite3.connect(db_path)
    rows = shell.execute(
        "SELECT cell, runs, finished, successful_runs, robot_success_pct, mean_fitness "
        "FROM cell_summary WHERE experiment = 'small' ORDER BY cell"
    ).fetchall()
    assert len(rows) == 4
    for cell, runs_, finished, successful, robot_pct, mean in rows:
        datas = by_cell[cell]
        assert (runs_, finished) == (2, 2)
        assert successful == sum(d.successful for d in datas)
        assert robot_pct == pytest.approx(100 * sum(d.successful_robots for d in datas) / 6)
        assert mean == pytest.approx(np.mean([d.mean_fitness for d in datas]))
    sets = shell.execute("SELECT memory_genome, finished FROM set_summary ORDER BY 1").fetchall()
    assert sets == [(0, 2), (1, 2)]  # p = 1 is left out, as in the paper's §5
    progress = shell.execute("SELECT * FROM experiment_progress").fetchall()
    assert progress == [("small", 8, 0, 0, 8, 0, 0, 100.0)]
    finals = shell.execute("SELECT COUNT(*) FROM final_automata WHERE kind = 'final'").fetchone()
    assert finals == (24,)
    results = shell.execute("SELECT COUNT(*) FROM run_results WHERE status = 'finished'").fetchone()
    assert results == (8,)
    assert json.loads(shell.execute("SELECT cell_json FROM run_results").fetchone()[0])


def test_progress_lists_every_experiment(storage: Storage) -> None:
    storage.register_experiment(experiment_file())
    other = SMALL_TEXT.replace('"small"', '"other"').replace("seeds = 2", "seeds = 1")
    storage.register_experiment(experiment_file(other))
    progress = storage.progress()
    assert [(p.name, p.total, p.done) for p in progress] == [("small", 8, 0), ("other", 4, 0)]
    assert [e.name for e in storage.experiments()] == ["small", "other"]


def test_every_connection_has_wal_foreign_keys_and_a_busy_timeout(storage: Storage) -> None:
    with storage._engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1
        assert connection.execute(text("PRAGMA busy_timeout")).scalar() == 60_000
    with pytest.raises(IntegrityError), storage._write() as session:
        session.execute(text("INSERT INTO automata VALUES (999, 0, 'final', '{}', 0.0, NULL)"))


def test_no_wal_on_a_network_file_system(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(connection_module, "file_system_type", lambda _path: "nfs4")
    with Storage(tmp_path / "nfs.db") as store, store._engine.connect() as connection:
        assert connection.execute(text("PRAGMA journal_mode")).scalar() == "delete"
        assert connection.execute(text("PRAGMA foreign_keys")).scalar() == 1


def test_file_system_type_finds_the_mount(tmp_path: Path) -> None:
    assert connection_module.file_system_type(tmp_path / "x.db") is not None


def test_registration_inserts_in_batches_so_memory_stays_flat(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(storage_module, "REGISTER_BATCH", 250)

    def peak_of_registering(seeds: int) -> int:
        text = SMALL_TEXT.replace('"small"', f'"s{seeds}"').replace("seeds = 2", f"seeds = {seeds}")
        with Storage(tmp_path / f"{seeds}.db") as store:
            file = experiment_file(text)
            tracemalloc.start()
            try:
                record, _ = store.register_experiment(file)
                peak = tracemalloc.get_traced_memory()[1]
            finally:
                tracemalloc.stop()
            runs = store.runs(record.experiment_id)
        expected = {(r.cell.index, r.replicate): r.seed for r in file.experiment.iter_runs()}
        assert {(r.cell, r.replicate): r.seed for r in runs} == expected
        return peak

    small, large = peak_of_registering(250), peak_of_registering(2000)  # 1,000 and 8,000 runs
    assert large < 1.5 * small


@pytest.mark.parametrize(
    "content",
    [b"hello, not a database\n", bytes(range(256)) * 20],
    ids=["text", "random-bytes"],
)
def test_a_file_that_is_not_sqlite_is_refused_and_left_as_it_was(
    tmp_path: Path, content: bytes
) -> None:
    path = tmp_path / "marb.db"
    path.write_bytes(content)
    with pytest.raises(NotAStoreError, match="is not a SQLite database"):
        Storage(path)
    assert path.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ["marb.db"]


def test_a_foreign_sqlite_file_is_refused_before_anything_is_written(tmp_path: Path) -> None:
    path = tmp_path / "other.db"
    with sqlite3.connect(path) as shell:
        shell.execute("CREATE TABLE notes (text TEXT)")
    before = path.read_bytes()
    with pytest.raises(NotAStoreError, match=r"tables \(notes\)"):
        Storage(path)
    assert path.read_bytes() == before  # not even switched to WAL mode
    with sqlite3.connect(path) as shell:
        assert shell.execute("PRAGMA journal_mode").fetchone() == ("delete",)


def finished_store(tmp_path: Path) -> Path:
    path = tmp_path / "good.db"
    with Storage(path) as store:
        record, _ = store.register_experiment(experiment_file())
        me = store.add_coordinator("local")
        for run in store.claim_runs(record.experiment_id, me, 8):
            store.finish_run(run.run_id, me, run_data(seed=run.run_id))
    with sqlite3.connect(path) as shell:
        shell.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        shell.execute("PRAGMA journal_mode = DELETE")
    return path


def test_a_truncated_database_is_refused_with_what_to_do(tmp_path: Path) -> None:
    good = finished_store(tmp_path).read_bytes()
    path = tmp_path / "truncated.db"
    path.write_bytes(good[: len(good) // 2])
    with pytest.raises(DatabaseFileError) as caught:
        Storage(path)
    message = str(caught.value)
    assert message.startswith(f"{path} is truncated: {len(good) // 2:,} bytes")
    assert ".recover" in message and "\n" not in message


def test_a_damaged_page_is_a_store_error_where_it_is_read(tmp_path: Path) -> None:
    store_path = finished_store(tmp_path)
    with sqlite3.connect(store_path) as shell:
        # The schema spans more than the first page; its pages stay whole.
        schema = {
            n for (n,) in shell.execute("SELECT pageno FROM dbstat WHERE name = 'sqlite_schema'")
        }
    good = bytearray(store_path.read_bytes())
    size = 4096
    for number in range(1, len(good) // size + 1):  # SQLite numbers pages from 1
        if number not in schema:
            start = (number - 1) * size
            good[start + 8 : start + 4000] = b"\xff" * 3992
    path = tmp_path / "damaged.db"
    path.write_bytes(bytes(good))
    with pytest.raises(DatabaseFileError) as caught, Storage(path, create=False) as store:
        store.progress()
    assert "database disk image is malformed" in str(caught.value)
    assert ".recover" in str(caught.value)


def test_a_full_disk_is_a_store_error_and_the_transaction_is_rolled_back(
    storage: Storage,
) -> None:
    record, _ = storage.register_experiment(experiment_file())
    me = storage.add_coordinator("local")
    first, second = storage.claim_runs(record.experiment_id, me, 2)
    assert storage.finish_run(first.run_id, me, run_data())

    @sqlalchemy_event.listens_for(storage._engine, "begin")
    def _full(connection: Any) -> None:
        pages = connection.exec_driver_sql("PRAGMA page_count").scalar()
        connection.exec_driver_sql(f"PRAGMA max_page_count = {pages}")

    storage._engine.dispose()  # new connections get the limit
    with pytest.raises(DatabaseFileError, match="database or disk is full; free disk space"):
        storage.finish_run(second.run_id, me, run_data(records=200))
    sqlalchemy_event.remove(storage._engine, "begin", _full)
    storage._engine.dispose()
    assert storage.get_run(second.run_id).status == "running"
    assert len(storage.snapshots(second.run_id)) == 0
    assert storage.finish_run(second.run_id, me, run_data(records=200))


def test_a_write_sqlite_refuses_as_read_only_is_one_line_with_what_to_do(storage: Storage) -> None:
    # What SQLite says for a file it may not write, without needing a user who cannot write.
    @sqlalchemy_event.listens_for(storage._engine, "connect")
    def _read_only(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.execute("PRAGMA query_only = ON")

    storage._engine.dispose()
    with pytest.raises(DatabaseFileError) as caught:
        storage.register_experiment(experiment_file())
    assert str(caught.value) == (
        f"{storage.path}: attempt to write a readonly database; make the file and its directory "
        "writable (SQLite keeps -wal and -shm files beside it), or give --db another file"
    )
    assert storage.experiments() == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes to read-only files")
def test_a_read_only_database_is_refused_with_what_to_do(tmp_path: Path) -> None:
    path = finished_store(tmp_path)
    path.chmod(0o444)
    with Storage(path) as store:
        assert [p.name for p in store.progress()] == ["small"]  # readable, as status needs
        with pytest.raises(DatabaseFileError, match="readonly database; make the file"):
            store.add_coordinator("local")


def test_a_path_with_uri_and_ini_characters_is_the_file_named(tmp_path: Path) -> None:
    folder = tmp_path / "a b?c#d%e"
    folder.mkdir()
    path = folder / "marb.db"
    with Storage(path) as store:
        store.register_experiment(experiment_file())
    with Storage(path, create=False) as store:
        assert [p.total for p in store.progress()] == [8]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a b?c#d%e"]


def test_a_damaged_store_whose_revision_reads_empty_is_damaged_not_foreign(tmp_path: Path) -> None:
    # A damaged page can read as a revision table with nothing in it; the other pages tell.
    store_path = finished_store(tmp_path)
    with sqlite3.connect(store_path) as shell:
        shell.execute("DELETE FROM alembic_version")
        (page,) = shell.execute("SELECT rootpage FROM sqlite_schema WHERE name = 'runs'").fetchone()
    damaged = bytearray(store_path.read_bytes())
    start = (page - 1) * 4096
    damaged[start + 8 : start + 4000] = b"\xff" * 3992
    path = tmp_path / "damaged.db"
    path.write_bytes(bytes(damaged))
    with pytest.raises(DatabaseFileError) as caught:
        Storage(path, create=False)
    assert "database disk image is malformed" in str(caught.value)
    assert ".recover" in str(caught.value)
    # Whole pages without a revision are a database of someone else's.
    with pytest.raises(NotAStoreError):
        Storage(store_path, create=False)
