"""SQLite engines for the store: pragmas on every connection and explicit transaction modes.

Every connection gets a busy timeout and foreign keys, and the file uses write-ahead logging
unless it lies on a network file system (where WAL's shared memory does not work), so readers
(``marbctl status``, ``marbctl report``, the sqlite3 shell) can query while a run writes.

pysqlite's own transaction handling starts transactions late and never as ``BEGIN IMMEDIATE``, so
the driver is put in autocommit mode and SQLAlchemy's ``begin`` emits the ``BEGIN`` itself: reads
use a deferred transaction, writes (``execution_options(marbctl_begin="IMMEDIATE")``) take the
write lock at once, which makes a read-then-write such as claiming runs atomic across processes
and lets a waiting writer use the busy timeout instead of failing with SQLITE_BUSY.
"""

from __future__ import annotations

import os
import sqlite3
import time
from pathlib import Path
from typing import Any

from sqlalchemy import URL, Engine, create_engine, event

#: How long a connection waits for a lock held by another process, in milliseconds.
BUSY_TIMEOUT_MS = 60_000

#: File systems on which SQLite's WAL mode is unsafe (no shared memory across hosts).
NETWORK_FILE_SYSTEMS = frozenset(
    {
        "nfs",
        "nfs4",
        "cifs",
        "smb3",
        "smbfs",
        "9p",
        "afs",
        "ceph",
        "fuse.sshfs",
        "fuse.glusterfs",
        "glusterfs",
        "lustre",
        "gpfs",
        "beegfs",
    }
)


def file_system_type(path: Path) -> str | None:
    """The type of the file system holding ``path`` (Linux ``/proc/mounts``), None if unknown."""
    try:
        mounts = Path("/proc/mounts").read_text().splitlines()
    except OSError:
        return None
    target = os.path.realpath(path.parent if not path.exists() else path)
    best, best_type = "", None
    for line in mounts:
        parts = line.split()
        if len(parts) < 3:
            continue
        mount_point = parts[1].replace("\\040", " ")
        inside = target == mount_point or target.startswith(mount_point.rstrip("/") + "/")
        if inside and len(mount_point) >= len(best):
            best, best_type = mount_point, parts[2]
    return best_type


def uses_wal(path: Path) -> bool:
    """Whether the store at ``path`` should use write-ahead logging."""
    return file_system_type(path) not in NETWORK_FILE_SYSTEMS


def switch_to_wal(dbapi_connection: sqlite3.Connection) -> None:
    """Put the file of ``dbapi_connection`` in WAL mode, waiting out other processes doing it.

    The switch needs the file to itself, and SQLite does not call the busy handler for it: two
    processes opening one new file at once would see one of them fail at once with "database is
    locked". A file already in WAL mode (every open after the first) takes no lock here; otherwise
    the switch is retried, with backoff, for as long as the busy timeout.
    """
    if dbapi_connection.execute("PRAGMA journal_mode").fetchone()[0] == "wal":
        return
    deadline = time.monotonic() + BUSY_TIMEOUT_MS / 1000
    pause = 0.001
    while True:
        try:
            dbapi_connection.execute("PRAGMA journal_mode = WAL").fetchone()
            return
        except sqlite3.OperationalError as error:
            if "locked" not in str(error) or time.monotonic() + pause > deadline:
                raise
        time.sleep(pause)
        pause = min(2 * pause, 0.1)


def make_engine(path: Path, *, foreign_keys: bool = True) -> Engine:
    """An engine on the SQLite file ``path`` with the store's connection settings.

    Args:
        path: the database file (created on first write).
        foreign_keys: enforce foreign keys; migrations turn them off, because a batch migration
            drops and re-creates tables, and a drop under ``ON DELETE CASCADE`` would delete the
            rows that refer to the table.
    """
    # A file this process may not write is still readable (status, report) without WAL; the
    # first write then fails with SQLite's read-only error, which the store reports.
    wal = uses_wal(path) and (not path.exists() or os.access(path, os.W_OK))
    # Pooled connections stay open between transactions: closing the last connection to a WAL
    # database checkpoints and removes the log, which cost ~20 ms per stored run. Workers never
    # inherit them (they are forked from a clean server, or run elsewhere).
    # URL.create, not a URL string: a '?', '#' or '%' in the path is part of the file name.
    engine = create_engine(URL.create("sqlite", database=str(path)))

    @event.listens_for(engine, "connect")
    def _connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute(f"PRAGMA busy_timeout = {BUSY_TIMEOUT_MS}")
        cursor.execute(f"PRAGMA foreign_keys = {'ON' if foreign_keys else 'OFF'}")
        if wal:
            switch_to_wal(dbapi_connection)
            # In WAL mode NORMAL is safe against corruption; a power cut may lose the last
            # transactions, which the runner then repeats.
            cursor.execute("PRAGMA synchronous = NORMAL")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _begin(connection: Any) -> None:
        mode = connection.get_execution_options().get("marbctl_begin", "DEFERRED")
        connection.exec_driver_sql(f"BEGIN {mode}")

    return engine
