"""Schema revisions: new stores at head, old ones refused, every past revision upgradable."""

from __future__ import annotations

import math
import shutil
import sqlite3
from pathlib import Path

import pytest
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import Engine, event

from marbctl.store import migration
from marbctl.store.connection import make_engine
from marbctl.store.migration import (
    NotAStoreError,
    SchemaOutdatedError,
    SchemaUnknownError,
    head_revision,
    known_revisions,
    migrations_dir,
    upgrade,
)
from marbctl.store.models import StoreBase
from marbctl.store.queries import window_activity
from marbctl.store.storage import Storage
from tests.store.conftest import run_data

REVISIONS = Path(__file__).resolve().parent / "revisions"
TABLES = ("experiments", "coordinators", "runs", "snapshots", "automata")


def revision_of(path: Path) -> str:
    with sqlite3.connect(path) as connection:
        return connection.execute("SELECT version_num FROM alembic_version").fetchone()[0]


def counts(path: Path) -> dict[str, int]:
    with sqlite3.connect(path) as connection:
        return {t: connection.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in TABLES}


def test_the_scripts_are_found_without_an_ini_file() -> None:
    assert (migrations_dir() / "env.py").is_file()
    assert known_revisions()[-1] == head_revision()


def test_a_new_database_is_created_at_head(db_path: Path) -> None:
    Storage(db_path).close()
    assert revision_of(db_path) == head_revision()


def test_the_migrations_build_exactly_the_models(db_path: Path) -> None:
    Storage(db_path).close()
    engine = make_engine(db_path)
    with engine.connect() as connection:
        differences = compare_metadata(MigrationContext.configure(connection), StoreBase.metadata)
    engine.dispose()
    assert differences == []


def test_an_older_revision_is_refused_with_the_upgrade_command(
    db_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    Storage(db_path).close()
    current = head_revision()
    monkeypatch.setattr(migration, "head_revision", lambda: "9999")
    monkeypatch.setattr(migration, "known_revisions", lambda: [current, "9999"])
    with pytest.raises(SchemaOutdatedError) as caught:
        Storage(db_path)
    assert f"marbctl db upgrade --db {db_path}" in str(caught.value)
    assert f"schema revision {current}, this marbctl needs 9999" in str(caught.value)


def test_an_unknown_revision_is_refused(db_path: Path) -> None:
    Storage(db_path).close()
    with sqlite3.connect(db_path) as connection:
        connection.execute("UPDATE alembic_version SET version_num = 'fromthefuture'")
    with pytest.raises(SchemaUnknownError, match="newer marbctl"):
        Storage(db_path)


def test_another_sqlite_database_is_refused(db_path: Path) -> None:
    with sqlite3.connect(db_path) as connection:
        connection.execute("CREATE TABLE stuff (x)")
    with pytest.raises(NotAStoreError, match="not a marbctl results database"):
        Storage(db_path)


def test_there_is_a_database_of_every_past_revision() -> None:
    files = {path.stem for path in REVISIONS.glob("*.db")}
    past = set(known_revisions()[:-1])
    missing = past - files
    assert not missing, (
        f"no database of revision(s) {sorted(missing)} in {REVISIONS}; before adding a revision, "
        "write one with `python -m tests.store.make_revision_db tests/store/revisions/<head>.db` "
        "and `git add -f` it"
    )
    assert files <= set(known_revisions())


@pytest.mark.parametrize("source", sorted(REVISIONS.glob("*.db")), ids=lambda p: p.stem)
def test_each_past_revision_upgrades_to_head_keeping_its_rows(source: Path, tmp_path: Path) -> None:
    path = tmp_path / source.name
    shutil.copy(source, path)
    assert revision_of(path) == source.stem
    before = counts(path)
    assert before["runs"] > 0 and before["snapshots"] > 0
    old, new = upgrade(path)
    assert (old, new) == (source.stem, head_revision())
    assert counts(path) == before
    with Storage(path) as storage:
        (progress,) = storage.progress()
        assert progress.done == 2
        finished = storage.runs(storage.get_experiment(progress.name).experiment_id, "finished")
        snapshots = storage.snapshots(finished[0].run_id)
        assert len(snapshots) > 0
        # Revision 0004 added the blocked-cycles count, 0005 the genome traffic; older runs
        # read as not recorded.
        assert ((snapshots["blocked_cycles"] == -1) == (source.stem < "0004")).all()
        traffic = source.stem >= "0005"
        assert (snapshots["matings"] == -1).all() != traffic
        assert (snapshots["genome_bytes"] == -1).all() != traffic
        assert (finished[0].matings is None) != traffic
        assert (finished[0].successful_genome_bytes is None) != traffic
    with sqlite3.connect(path) as connection:
        assert connection.execute("SELECT COUNT(*) FROM cell_summary").fetchone()[0] > 0
        # Revision 0006 shows the traffic in the views, NULL where it was not recorded.
        (matings,) = connection.execute(
            "SELECT matings FROM run_results WHERE run_id = ?", (finished[0].run_id,)
        ).fetchone()
        assert (matings is None) != traffic
        per_robot = connection.execute(
            "SELECT matings_per_robot, genome_bytes_per_robot FROM cell_summary WHERE finished > 0"
        ).fetchall()
        assert all((m is None) != traffic and (b is None) != traffic for m, b in per_robot)


def test_runs_stored_before_0004_have_no_blocked_share_in_the_report(tmp_path: Path) -> None:
    path = tmp_path / "0003.db"
    shutil.copy(REVISIONS / "0003.db", path)
    upgrade(path)
    with Storage(path) as storage:
        (progress,) = storage.progress()
        experiment_id = storage.get_experiment(progress.name).experiment_id
        activity = window_activity(storage, experiment_id, 1000)
    assert len(activity) == 2
    for active in activity.values():
        assert active.blocked_cycles is None and math.isnan(active.blocked_share)
        assert active.moving_share >= 0


def test_a_0004_database_upgraded_keeps_null_traffic_and_stores_new_runs_with_theirs(
    tmp_path: Path,
) -> None:
    path = tmp_path / "0004.db"
    shutil.copy(REVISIONS / "0004.db", path)
    upgrade(path)
    data = run_data(seed=9)
    with Storage(path) as storage:
        (progress,) = storage.progress()
        experiment_id = storage.get_experiment(progress.name).experiment_id
        coordinator = storage.add_coordinator("local")
        (claimed,) = storage.claim_runs(experiment_id, coordinator, 1)
        assert storage.finish_run(claimed.run_id, coordinator, data)
    with sqlite3.connect(path) as connection:
        runs = connection.execute(
            "SELECT run_id, matings, genome_bytes, successful_genome_bytes FROM runs "
            "WHERE status = 'finished' ORDER BY run_id"
        ).fetchall()
        snapshots = dict(
            connection.execute(
                "SELECT run_id, COUNT(matings) + COUNT(genome_bytes) FROM snapshots GROUP BY run_id"
            ).fetchall()
        )
    *old, new = runs
    assert len(old) == 2 and all(row[1:] == (None, None, None) for row in old)
    assert all(snapshots[row[0]] == 0 for row in old)
    assert new == (
        claimed.run_id,
        data.matings,
        data.genome_bytes,
        data.successful_genome_bytes,
    )
    assert snapshots[claimed.run_id] == 2 * len(data.snapshots)


def test_the_migrations_give_each_table_the_models_rowid_choice(db_path: Path) -> None:
    # compare_metadata does not look at WITHOUT ROWID, which matters for size (revision 0003).
    Storage(db_path).close()
    with sqlite3.connect(db_path) as connection:
        sql = dict(connection.execute("SELECT name, sql FROM sqlite_master WHERE type = 'table'"))
    for table in StoreBase.metadata.sorted_tables:
        with_rowid = table.dialect_options["sqlite"]["with_rowid"]
        assert ("WITHOUT ROWID" not in sql[table.name]) == (with_rowid is not False), table.name


def test_creating_a_database_is_one_transaction(tmp_path: Path) -> None:
    # Alembic commits after each revision unless it runs inside the caller's transaction; a
    # second coordinator then read the half-built schema and refused it as "outdated".
    commits: list[object] = []

    def count(connection: object) -> None:
        commits.append(connection)

    event.listen(Engine, "commit", count)
    try:
        assert upgrade(tmp_path / "new.db") == (None, head_revision())
    finally:
        event.remove(Engine, "commit", count)
    assert len(commits) == 1


def test_upgrading_a_database_from_a_newer_marbctl_is_refused(db_path: Path) -> None:
    Storage(db_path).close()
    with sqlite3.connect(db_path) as connection:
        connection.execute("UPDATE alembic_version SET version_num = '9999'")
    with pytest.raises(SchemaUnknownError, match="'9999', unknown to this marbctl"):
        upgrade(db_path)
    assert revision_of(db_path) == "9999"
