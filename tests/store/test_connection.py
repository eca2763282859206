"""The store's SQLite connections: WAL mode switched on safely when processes open one new file."""

from __future__ import annotations

import sqlite3
import threading
import time
from pathlib import Path

from sqlalchemy import text

from marbctl.store.connection import make_engine, switch_to_wal


def test_switching_to_wal_waits_for_a_reader_of_the_file(tmp_path: Path) -> None:
    path = tmp_path / "new.db"
    reader = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    reader.execute("CREATE TABLE t (x)")
    reader.execute("BEGIN")
    reader.execute("SELECT * FROM t").fetchall()  # holds a shared lock until COMMIT
    opener = sqlite3.connect(path, isolation_level=None)
    release = threading.Timer(0.3, reader.execute, ("COMMIT",))
    release.start()
    started = time.monotonic()
    switch_to_wal(opener)
    waited = time.monotonic() - started
    release.join()
    assert opener.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    assert waited >= 0.25
    reader.close()
    opener.close()


def test_switching_a_file_already_in_wal_takes_no_lock(tmp_path: Path) -> None:
    path = tmp_path / "wal.db"
    first = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
    switch_to_wal(first)
    first.execute("CREATE TABLE t (x)")
    first.execute("BEGIN EXCLUSIVE")  # a writer in WAL mode: others may still read
    second = sqlite3.connect(path, isolation_level=None)
    started = time.monotonic()
    switch_to_wal(second)
    assert time.monotonic() - started < 1.0
    first.execute("COMMIT")
    first.close()
    second.close()


def test_many_engines_opening_one_new_file_at_once_all_get_wal(tmp_path: Path) -> None:
    errors: list[str] = []

    def open_and_write(path: Path, together: threading.Barrier) -> None:
        engine = make_engine(path)
        together.wait()
        try:
            with engine.connect() as connection:
                writer = connection.execution_options(marbctl_begin="IMMEDIATE")
                with writer.begin():
                    writer.execute(text("CREATE TABLE IF NOT EXISTS t (x)"))
                    writer.execute(text("INSERT INTO t VALUES (1)"))
                mode = connection.execute(text("PRAGMA journal_mode")).scalar()
                connection.rollback()
                if mode != "wal":
                    errors.append(f"journal mode {mode}")
        except Exception as error:  # collected: a thread's exception would not fail the test
            errors.append(repr(error))
        finally:
            engine.dispose()

    for trial in range(25):
        path, together = tmp_path / f"new-{trial}.db", threading.Barrier(8)
        threads = [threading.Thread(target=open_and_write, args=(path, together)) for _ in range(8)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
        connection = sqlite3.connect(path)
        assert connection.execute("SELECT COUNT(*) FROM t").fetchone() == (8,)
        connection.close()
    assert errors == []
