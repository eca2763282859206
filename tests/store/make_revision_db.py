"""Write a small database at the current head, for tests/store/revisions/.

Run it before adding a schema revision, so the test keeps one file of each past revision:
``python -m tests.store.make_revision_db tests/store/revisions/<head>.db``, then
``git add -f`` the file (``*.db`` is ignored elsewhere in the repository).
"""

from __future__ import annotations

import sys
from pathlib import Path

from marbctl.store.migration import head_revision
from marbctl.store.storage import Storage
from tests.store.conftest import PROVENANCE, experiment_file, run_data


def make(path: Path) -> None:
    """A store with one experiment of 8 runs: 2 finished, 1 failed, 1 killed, 4 pending."""
    with Storage(path) as storage:
        record, _ = storage.register_experiment(experiment_file())
        coordinator = storage.add_coordinator("local")
        runs = storage.claim_runs(record.experiment_id, coordinator, 4)
        storage.finish_run(runs[0].run_id, coordinator, run_data(seed=1))
        storage.finish_run(runs[1].run_id, coordinator, run_data(seed=2))
        storage.fail_run(runs[2].run_id, coordinator, "Traceback: ValueError", 0.1, PROVENANCE)
        storage.kill_runs(coordinator)
        storage.stop_coordinator(coordinator)


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(f"{head_revision()}.db")
    target.unlink(missing_ok=True)
    make(target)
    # One file, not three: fold the write-ahead log back into the database.
    import sqlite3

    connection = sqlite3.connect(target)
    connection.execute("PRAGMA journal_mode = DELETE")
    connection.close()
    print(target)
