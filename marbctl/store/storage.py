"""The storage API of the results store: take ids, return frozen domain objects.

The coordinator of ``marbctl run`` is the only writer; readers may be any number of processes.
A run goes ``pending -> running -> finished | failed | killed``. ``running`` belongs to one
coordinator, whose heartbeat row says whether it is alive; a running run of a dead coordinator is
stale and goes back to ``pending``. Claiming is one ``UPDATE ... RETURNING`` inside a
``BEGIN IMMEDIATE`` transaction, so two coordinators never claim the same run, and a finished
run is stored in one transaction only if its coordinator still holds it.
"""

from __future__ import annotations

import json
import os
import socket
import sqlite3
import tomllib
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from sqlalchemy import CursorResult, Engine, create_engine, func, insert, select, update
from sqlalchemy.exc import DatabaseError, DBAPIError, OperationalError
from sqlalchemy.orm import Session

from marbctl.store.connection import make_engine
from marbctl.store.migration import (
    NotAStoreError,
    StoreError,
    check_revision,
    current_revision,
    upgrade,
)
from marbctl.store.models import (
    RUN_STATUSES,
    AutomatonModel,
    CoordinatorModel,
    ExperimentModel,
    RunModel,
    SnapshotModel,
)

if TYPE_CHECKING:
    from marbctl.experiment import ExperimentFile

#: Snapshot columns in the order of the engine's ``SNAPSHOT_DTYPE`` (run_id comes first).
SNAPSHOT_COLUMNS = tuple(
    column.name for column in SnapshotModel.__table__.columns if column.name != "run_id"
)


class ExperimentChangedError(StoreError):
    """An experiment file whose definition differs from the one registered under its name."""


class ExperimentNotFoundError(StoreError):
    """No experiment of that name in the database."""


class RunNotFoundError(StoreError):
    """No run with that id in the database."""


class DatabaseFileError(StoreError):
    """A database file that SQLite cannot read or write: damaged, truncated, read-only, full."""


#: The first 16 bytes of every SQLite 3 database file.
SQLITE_HEADER = b"SQLite format 3\x00"

#: Runs inserted per statement when an experiment is registered; memory stays flat however
#: large the study.
REGISTER_BATCH = 5_000


def is_file_error(error: DBAPIError) -> bool:
    """Whether SQLite failed because of the file (damaged, read-only, full, locked, missing).

    Constraint and binding errors are not: they are marbctl's own bugs and keep their traceback.
    """
    return isinstance(error, OperationalError) or type(error) is DatabaseError


def database_error(path: Path, error: DBAPIError | sqlite3.Error) -> DatabaseFileError:
    """A one-line error for a failed SQLite call on ``path``, with what to do about it."""
    reason = str(error.orig if isinstance(error, DBAPIError) else error)
    lower = reason.lower()
    if "readonly" in lower or "read-only" in lower:
        hint = (
            "make the file and its directory writable (SQLite keeps -wal and -shm files beside "
            "it), or give --db another file"
        )
    elif "full" in lower:
        hint = "free disk space, then run the same command again: what is stored is kept"
    elif "malformed" in lower or "not a database" in lower or "corrupt" in lower:
        hint = (
            "the file is damaged: restore it from a backup, or recover what is readable with: "
            f"sqlite3 {path} .recover | sqlite3 recovered.db"
        )
    elif "locked" in lower or "busy" in lower:
        hint = "another process holds its lock too long; try again when it is done"
    else:
        hint = "check the path, its permissions and the disk"
    return DatabaseFileError(f"{path}: {reason}; {hint}")


def file_revision(path: Path) -> str | None:
    """The revision of an existing file, read without writing to it (not even its journal mode).

    Raises:
        NotAStoreError: not a SQLite file, or a SQLite file without marbctl's schema.
        DatabaseFileError: a truncated, unreadable or damaged file.
    """
    if path.is_dir():
        raise StoreError(f"{path} is a directory; --db takes a database file")
    try:
        with path.open("rb") as stream:
            header = stream.read(100)
        size = path.stat().st_size
    except OSError as error:
        raise DatabaseFileError(f"cannot read {path}: {error.strerror}") from None
    if not header:
        return None
    if len(header) < 100 or header[:16] != SQLITE_HEADER:
        raise NotAStoreError(
            f"{path} is not a SQLite database (it does not start with SQLite's header); "
            "give --db a marbctl results database, or a new file name to create one"
        )
    page_size = int.from_bytes(header[16:18], "big")
    page_size = 65536 if page_size == 1 else page_size
    pages = int.from_bytes(header[28:32], "big")
    # The page count in the header is valid when its "valid for" counter matches the file's
    # change counter (SQLite's file format, section 1.3.7).
    if header[24:28] == header[92:96] and size < pages * page_size:
        raise DatabaseFileError(
            f"{path} is truncated: {size:,} bytes where its header promises "
            f"{pages * page_size:,}; restore it from a backup, or recover what is readable "
            f"with: sqlite3 {path} .recover | sqlite3 recovered.db"
        )
    uri = f"{path.absolute().as_uri()}?mode=ro"
    engine = create_engine("sqlite://", creator=lambda: sqlite3.connect(uri, uri=True))
    try:
        with engine.connect() as connection:
            try:
                return current_revision(connection)
            except NotAStoreError:
                # A damaged page can read as a revision table holding nothing: tell a damaged
                # store from a foreign database by SQLite's own check of the pages.
                problems = [row[0] for row in connection.exec_driver_sql("PRAGMA quick_check")]
                if problems != ["ok"]:
                    damage = sqlite3.DatabaseError(
                        f"database disk image is malformed ({problems[0]})"
                    )
                    raise database_error(path, damage) from None
                raise
    except DBAPIError as error:
        raise database_error(path, error) from None
    finally:
        engine.dispose()


#: A coordinator whose heartbeat is older than this many seconds is dead (it beats every 5 s).
STALE_AFTER_S = 60.0


def utcnow() -> datetime:
    """The current time in UTC as a naive datetime (the store's timestamps are UTC)."""
    return datetime.now(UTC).replace(tzinfo=None)


@dataclass(frozen=True)
class ExperimentRecord:
    """An experiment as registered: its identity, its file and its definition."""

    experiment_id: int
    name: str
    description: str
    file_path: str
    file_text: str
    fingerprint: str
    seeds: int
    base_seed: int
    settings: dict[str, Any]
    grid: dict[str, list[Any]]
    created_at: datetime


@dataclass(frozen=True)
class Provenance:
    """Where and with what a run was computed."""

    marbctl_version: str
    git_commit: str | None
    host: str
    python_version: str
    numpy_version: str
    numba_version: str | None


@dataclass(frozen=True)
class RunRecord:
    """One run's row: identity, factors, status and (when finished) its results.

    The genome traffic (``matings``, ``genome_bytes``, ``successful_genome_bytes``: see
    :class:`RunData`) is None until the run is finished, and in runs stored before schema
    revision 0005.
    """

    run_id: int
    experiment_id: int
    cell: int
    replicate: int
    seed: int
    memory_genome: bool
    task: str
    recombination: str
    parents: int
    cell_values: dict[str, Any]
    settings: dict[str, Any]
    status: str
    attempts: int
    coordinator_id: str | None
    started_at: datetime | None
    finished_at: datetime | None
    duration_s: float | None
    error: str | None
    successful_robots: int | None
    robots: int | None
    mean_fitness: float | None
    successful: bool | None
    matings: int | None
    genome_bytes: int | None
    successful_genome_bytes: int | None


@dataclass(frozen=True)
class StoredAutomaton:
    """A robot's final genome or Memory Genome as stored: automaton JSON text and fitness."""

    run_id: int
    robot: int
    kind: str
    automaton_json: str
    fitness: float
    behaviour_group: str | None = None

    def automaton(self) -> Any:
        """The :class:`marbctl.model.automaton.Automaton` parsed from the JSON."""
        from marbctl.model.automaton import Automaton

        return Automaton.from_json(json.loads(self.automaton_json))


@dataclass(frozen=True)
class ExperimentProgress:
    """How far an experiment is: its runs counted by status."""

    name: str
    counts: dict[str, int]
    stale: int = 0

    @property
    def total(self) -> int:
        """All runs of the experiment."""
        return sum(self.counts.values())

    @property
    def done(self) -> int:
        """Finished runs."""
        return self.counts.get("finished", 0)


@dataclass(frozen=True)
class RunData:
    """A finished run, ready to store: what the coordinator writes in one transaction.

    Made by the worker that computed the run (:func:`marbctl.worker.run_data_from_result`).

    Attributes:
        successful_robots: robots with positive final fitness.
        robots: swarm size.
        mean_fitness: mean final fitness, negatives counted as 0.
        successful: at least one successful robot.
        matings: reproductions in which a robot received a child, summed over the robots.
        genome_bytes: bytes of genome the robots received for them (marbctl.model.wire).
        successful_genome_bytes: the bytes the successful robots received, summed over them.
        snapshots: structured array of the engine's ``SNAPSHOT_DTYPE``, shape (records,).
        automata: (robot, kind, automaton JSON text, fitness, behaviour group or None) per
            stored automaton.
        duration_s: compute time of the run in seconds.
        provenance: versions and host of the worker that computed it.
    """

    successful_robots: int
    robots: int
    mean_fitness: float
    successful: bool
    matings: int
    genome_bytes: int
    successful_genome_bytes: int
    snapshots: np.ndarray
    automata: tuple[tuple[int, str, str, float, str | None], ...]
    duration_s: float
    provenance: Provenance


def _has_variants(file_text: str) -> bool:
    """Whether a registered experiment file has ``[[variants]]`` (False for text that is not
    TOML, which registering refuses)."""
    try:
        return bool(tomllib.loads(file_text).get("variants"))
    except tomllib.TOMLDecodeError:
        return False


def _experiment_record(row: ExperimentModel) -> ExperimentRecord:
    return ExperimentRecord(
        experiment_id=row.experiment_id,
        name=row.name,
        description=row.description,
        file_path=row.file_path,
        file_text=row.file_text,
        fingerprint=row.fingerprint,
        seeds=row.seeds,
        base_seed=row.base_seed,
        settings=json.loads(row.settings_json),
        grid=json.loads(row.grid_json),
        created_at=row.created_at,
    )


def _run_record(row: RunModel) -> RunRecord:
    return RunRecord(
        run_id=row.run_id,
        experiment_id=row.experiment_id,
        cell=row.cell,
        replicate=row.replicate,
        seed=row.seed,
        memory_genome=row.memory_genome,
        task=row.task,
        recombination=row.recombination,
        parents=row.parents,
        cell_values=json.loads(row.cell_json),
        settings=json.loads(row.settings_json),
        status=row.status,
        attempts=row.attempts,
        coordinator_id=row.coordinator_id,
        started_at=row.started_at,
        finished_at=row.finished_at,
        duration_s=row.duration_s,
        error=row.error,
        successful_robots=row.successful_robots,
        robots=row.robots,
        mean_fitness=row.mean_fitness,
        successful=row.successful,
        matings=row.matings,
        genome_bytes=row.genome_bytes,
        successful_genome_bytes=row.successful_genome_bytes,
    )


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class Storage:
    """The results store in one SQLite file.

    Opening checks the schema revision: a missing or empty file is created at head, an older
    revision is refused with the command that upgrades it.

    Args:
        path: the database file.
        create: create a missing database; False raises :class:`StoreError` instead.

    Raises:
        SchemaOutdatedError: the file is at an older revision.
        SchemaUnknownError: the file is at a revision from a newer marbctl.
        NotAStoreError: the file is some other SQLite database.
    """

    def __init__(self, path: str | Path, *, create: bool = True) -> None:
        self.path = Path(path)
        if not create and not self.path.exists():
            raise StoreError(f"no database at {self.path}; `marbctl run` creates one")
        # Checked before the store's own engine touches the file: that engine switches it to
        # WAL mode, a write that a foreign or damaged file must never get.
        revision = file_revision(self.path) if self.path.exists() else None
        if revision is None:
            if not create:
                raise StoreError(f"{self.path} is empty; `marbctl run` creates the schema")
            try:
                upgrade(self.path)
            except DBAPIError as error:
                raise database_error(self.path, error) from None
        else:
            check_revision(self.path, revision)
        self._engine: Engine = make_engine(self.path)
        try:
            with self._engine.connect():
                pass
        except DBAPIError as error:
            self._engine.dispose()
            raise database_error(self.path, error) from None

    def close(self) -> None:
        """Release the engine's resources."""
        self._engine.dispose()

    def __enter__(self) -> Storage:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    @contextmanager
    def _read(self) -> Iterator[Session]:
        try:
            with Session(self._engine, expire_on_commit=False) as session, session.begin():
                yield session
        except DBAPIError as error:
            if not is_file_error(error):
                raise
            raise database_error(self.path, error) from None

    @contextmanager
    def _write(self) -> Iterator[Session]:
        try:
            with self._engine.connect() as connection:
                connection.execution_options(marbctl_begin="IMMEDIATE")
                with Session(bind=connection, expire_on_commit=False) as session, session.begin():
                    yield session
        except DBAPIError as error:
            if not is_file_error(error):
                raise
            raise database_error(self.path, error) from None

    # Experiments.

    def register_experiment(self, file: ExperimentFile) -> tuple[ExperimentRecord, bool]:
        """Register an experiment and all its runs as pending, or find it registered.

        A registered experiment may grow by seeds: the same definition with a larger ``seeds``
        adds the new replicates of every cell as pending runs and leaves the existing runs and
        their seeds as they are (a run's seed depends only on its cell and replicate). Runs are
        inserted in batches of :data:`REGISTER_BATCH`, so memory does not grow with the study.

        Returns:
            The experiment (as registered now) and whether it was new.

        Raises:
            ExperimentChangedError: the name is registered with a different definition (other
                than more seeds).
        """
        experiment = file.experiment
        fingerprint = experiment.fingerprint()
        with self._write() as session:
            row = session.scalars(
                select(ExperimentModel).where(ExperimentModel.name == experiment.name)
            ).one_or_none()
            if row is not None:
                if row.fingerprint == fingerprint:
                    return _experiment_record(row), False
                if not experiment.grows(row.fingerprint, row.seeds):
                    raise ExperimentChangedError(self._changed_message(row, file))
                first = row.seeds
                row.seeds, row.fingerprint = experiment.seeds, fingerprint
                row.file_path, row.file_text = str(file.path), file.text
                self._insert_runs(session, row.experiment_id, experiment, first)
                return _experiment_record(row), False
            row = ExperimentModel(
                name=experiment.name,
                description=experiment.description,
                file_path=str(file.path),
                file_text=file.text,
                fingerprint=fingerprint,
                seeds=experiment.seeds,
                base_seed=experiment.base_seed,
                settings_json=json.dumps(experiment.base_settings.model_dump(mode="json")),
                grid_json=json.dumps(experiment.varied),
                created_at=utcnow(),
            )
            session.add(row)
            session.flush()
            self._insert_runs(session, row.experiment_id, experiment, 0)
            return _experiment_record(row), True

    def _insert_runs(
        self, session: Session, experiment_id: int, experiment: Any, first_replicate: int
    ) -> None:
        """Insert the runs of replicates ``first_replicate`` onwards as pending, in batches."""
        now = utcnow()
        batch: list[dict[str, Any]] = []
        for spec in experiment.iter_runs(first_replicate):
            settings = spec.settings
            batch.append(
                {
                    "experiment_id": experiment_id,
                    "cell": spec.cell.index,
                    "replicate": spec.replicate,
                    "seed": spec.seed,
                    "memory_genome": settings.memory_genome,
                    "task": settings.task,
                    "recombination": settings.recombination,
                    "parents": settings.parents,
                    "cell_json": json.dumps(dict(spec.cell.varied)),
                    "settings_json": settings.model_dump_json(),
                    "status": "pending",
                    "attempts": 0,
                    "created_at": now,
                }
            )
            if len(batch) == REGISTER_BATCH:
                session.execute(insert(RunModel), batch)
                batch = []
        if batch:
            session.execute(insert(RunModel), batch)

    def _changed_message(self, row: ExperimentModel, file: ExperimentFile) -> str:
        old = json.loads(row.settings_json), json.loads(row.grid_json), row.seeds, row.base_seed
        new = file.experiment
        changed = []
        if old[2] > new.seeds:
            changed.append(f"seeds {old[2]} -> {new.seeds}, fewer")
        elif old[2] != new.seeds:
            changed.append(f"seeds {old[2]} -> {new.seeds}")
        if old[3] != new.base_seed:
            changed.append(f"base_seed {old[3]} -> {new.base_seed}")
        # The variants' keys are among the stored varied settings, but not the variants.
        variants = " or [[variants]]" if new.variants or _has_variants(row.file_text) else ""
        if old[1] != new.varied:
            changed.append(f"[grid]{variants}")
        if not changed:
            changed.append(f"[settings]{variants}")
        return (
            f"experiment {row.name!r} in {self.path} was registered from {row.file_path} with a "
            f"different definition ({', '.join(changed)} changed in {file.path}); its runs would "
            "no longer match the file. Only more seeds may be added to a registered study; give "
            "the changed study a new `name` in the file, or run it against another database "
            "with --db; the registered text is in experiments.file_text"
        )

    def get_experiment(self, name: str) -> ExperimentRecord:
        """The experiment called ``name``.

        Raises:
            ExperimentNotFoundError: no such experiment.
        """
        with self._read() as session:
            row = session.scalars(
                select(ExperimentModel).where(ExperimentModel.name == name)
            ).one_or_none()
            if row is None:
                raise ExperimentNotFoundError(f"no experiment {name!r} in {self.path}")
            return _experiment_record(row)

    def experiments(self) -> list[ExperimentRecord]:
        """Every experiment, in the order registered."""
        with self._read() as session:
            rows = session.scalars(select(ExperimentModel).order_by(ExperimentModel.experiment_id))
            return [_experiment_record(row) for row in rows]

    def progress(self, stale_after_s: float = STALE_AFTER_S) -> list[ExperimentProgress]:
        """Runs by status of every experiment, in the order registered.

        ``stale`` counts the running runs whose coordinator is dead (see
        :meth:`release_stale_runs`); the next ``marbctl run`` runs them again.
        """
        with self._read() as session:
            dead = _dead_coordinators(session, None, stale_after_s)
            stale = dict(
                session.execute(
                    select(RunModel.experiment_id, func.count())
                    .where(RunModel.status == "running", RunModel.coordinator_id.in_(dead))
                    .group_by(RunModel.experiment_id)
                ).all()
            )
            names = session.execute(
                select(ExperimentModel.experiment_id, ExperimentModel.name).order_by(
                    ExperimentModel.experiment_id
                )
            ).all()
            counts = session.execute(
                select(RunModel.experiment_id, RunModel.status, func.count()).group_by(
                    RunModel.experiment_id, RunModel.status
                )
            ).all()
        by_id: dict[int, dict[str, int]] = {eid: dict.fromkeys(RUN_STATUSES, 0) for eid, _ in names}
        for eid, status, count in counts:
            by_id[eid][status] = count
        return [ExperimentProgress(name, by_id[eid], stale.get(eid, 0)) for eid, name in names]

    def status_counts(self, experiment_id: int) -> dict[str, int]:
        """Runs of one experiment by status (every status present, zero where none)."""
        with self._read() as session:
            rows = session.execute(
                select(RunModel.status, func.count())
                .where(RunModel.experiment_id == experiment_id)
                .group_by(RunModel.status)
            ).all()
        counts: dict[str, int] = dict.fromkeys(RUN_STATUSES, 0)
        counts.update({status: count for status, count in rows})
        return counts

    # Coordinators.

    def add_coordinator(self, executor: str) -> str:
        """Register this process as a coordinator; returns its id."""
        coordinator_id = str(uuid.uuid4())
        now = utcnow()
        with self._write() as session:
            session.add(
                CoordinatorModel(
                    coordinator_id=coordinator_id,
                    host=socket.gethostname(),
                    pid=os.getpid(),
                    executor=executor,
                    started_at=now,
                    heartbeat_at=now,
                )
            )
        return coordinator_id

    def beat(self, coordinator_id: str) -> None:
        """Record that the coordinator is alive."""
        with self._write() as session:
            _update(
                session,
                update(CoordinatorModel)
                .where(CoordinatorModel.coordinator_id == coordinator_id)
                .values(heartbeat_at=utcnow()),
            )

    def stop_coordinator(self, coordinator_id: str) -> None:
        """Record that the coordinator has ended."""
        with self._write() as session:
            _update(
                session,
                update(CoordinatorModel)
                .where(CoordinatorModel.coordinator_id == coordinator_id)
                .values(stopped_at=utcnow()),
            )

    def release_stale_runs(self, experiment_id: int, stale_after_s: float) -> int:
        """Put the running runs of dead coordinators back to pending.

        A coordinator is dead when it has stopped, when its heartbeat is older than
        ``stale_after_s``, or when it ran on this host and its process no longer exists.

        Returns:
            How many runs were released.
        """
        with self._write() as session:
            dead = _dead_coordinators(session, experiment_id, stale_after_s)
            orphans = _update(
                session,
                update(RunModel)
                .where(
                    RunModel.experiment_id == experiment_id,
                    RunModel.status == "running",
                    RunModel.coordinator_id.is_(None),
                )
                .values(status="pending"),
            )
            if not dead:
                return orphans
            released = _update(
                session,
                update(RunModel)
                .where(
                    RunModel.experiment_id == experiment_id,
                    RunModel.status == "running",
                    RunModel.coordinator_id.in_(dead),
                )
                .values(status="pending"),
            )
            return released + orphans

    # Runs.

    def reset_failed(self, experiment_id: int) -> int:
        """Put the failed runs back to pending; returns how many."""
        with self._write() as session:
            return _update(
                session,
                update(RunModel)
                .where(RunModel.experiment_id == experiment_id, RunModel.status == "failed")
                .values(status="pending"),
            )

    def claim_runs(self, experiment_id: int, coordinator_id: str, limit: int) -> list[RunRecord]:
        """Atomically take up to ``limit`` pending or killed runs, lowest run id first."""
        if limit <= 0:
            return []
        with self._write() as session:
            wanted = (
                select(RunModel.run_id)
                .where(
                    RunModel.experiment_id == experiment_id,
                    RunModel.status.in_(("pending", "killed")),
                )
                .order_by(RunModel.run_id)
                .limit(limit)
                .scalar_subquery()
            )
            claimed = session.scalars(
                update(RunModel)
                .where(RunModel.run_id.in_(wanted))
                .values(
                    status="running",
                    coordinator_id=coordinator_id,
                    started_at=utcnow(),
                    attempts=RunModel.attempts + 1,
                    error=None,
                )
                .returning(RunModel.run_id)
            ).all()
            rows = session.scalars(
                select(RunModel).where(RunModel.run_id.in_(claimed)).order_by(RunModel.run_id)
            )
            return [_run_record(row) for row in rows]

    def _held(self, run_id: int, coordinator_id: str) -> Any:
        return (
            RunModel.run_id == run_id,
            RunModel.status == "running",
            RunModel.coordinator_id == coordinator_id,
        )

    def finish_run(self, run_id: int, coordinator_id: str, data: RunData) -> bool:
        """Store a finished run (row, snapshots, automata) in one transaction.

        Returns:
            False, storing nothing, if the coordinator no longer holds the run.
        """
        provenance = data.provenance
        with self._write() as session:
            held = _update(
                session,
                update(RunModel)
                .where(*self._held(run_id, coordinator_id))
                .values(
                    status="finished",
                    finished_at=utcnow(),
                    duration_s=data.duration_s,
                    error=None,
                    successful_robots=data.successful_robots,
                    robots=data.robots,
                    mean_fitness=data.mean_fitness,
                    successful=data.successful,
                    matings=data.matings,
                    genome_bytes=data.genome_bytes,
                    successful_genome_bytes=data.successful_genome_bytes,
                    **_provenance_values(provenance),
                ),
            )
            if held != 1:
                return False
            connection = session.connection()
            names = data.snapshots.dtype.names or ()
            columns = ", ".join(("run_id", *names))
            marks = ", ".join("?" * (len(names) + 1))
            # tolist() turns the structured array into tuples of Python scalars in C; binding
            # those through the driver's executemany is the fast path (see benchmarks/).
            connection.exec_driver_sql(
                f"INSERT INTO snapshots ({columns}) VALUES ({marks})",
                [(run_id, *row) for row in data.snapshots.tolist()],
            )
            connection.exec_driver_sql(
                "INSERT INTO automata (run_id, robot, kind, automaton_json, fitness, "
                "behaviour_group) VALUES (?, ?, ?, ?, ?, ?)",
                [(run_id, *automaton) for automaton in data.automata],
            )
            return True

    def fail_run(
        self,
        run_id: int,
        coordinator_id: str,
        error: str,
        duration_s: float | None,
        provenance: Provenance | None,
    ) -> bool:
        """Mark a run failed with its error text (a traceback); False if no longer held."""
        values: dict[str, Any] = {
            "status": "failed",
            "finished_at": utcnow(),
            "duration_s": duration_s,
            "error": error,
        }
        if provenance is not None:
            values.update(_provenance_values(provenance))
        with self._write() as session:
            held = _update(
                session,
                update(RunModel).where(*self._held(run_id, coordinator_id)).values(**values),
            )
            return held == 1

    def kill_runs(self, coordinator_id: str, reason: str = "interrupted") -> int:
        """Mark every run the coordinator is running killed, to run again; how many.

        Args:
            coordinator_id: the coordinator.
            reason: why, kept in the runs' ``error`` until they run again.
        """
        with self._write() as session:
            return _update(
                session,
                update(RunModel)
                .where(RunModel.status == "running", RunModel.coordinator_id == coordinator_id)
                .values(status="killed", finished_at=utcnow(), error=reason),
            )

    def get_run(self, run_id: int) -> RunRecord:
        """One run.

        Raises:
            RunNotFoundError: no such run.
        """
        with self._read() as session:
            return _run_record(self._run_row(session, run_id))

    def _run_row(self, session: Session, run_id: int) -> RunModel:
        row = session.get(RunModel, run_id)
        if row is None:
            raise RunNotFoundError(f"no run {run_id} in {self.path}")
        return row

    def provenance(self, run_id: int) -> Provenance | None:
        """Where and with what a run was computed, None before a worker reported it.

        Raises:
            RunNotFoundError: no such run.
        """
        with self._read() as session:
            row = self._run_row(session, run_id)
            if row.marbctl_version is None:
                return None
            return Provenance(
                marbctl_version=row.marbctl_version,
                git_commit=row.git_commit,
                host=row.host or "",
                python_version=row.python_version or "",
                numpy_version=row.numpy_version or "",
                numba_version=row.numba_version,
            )

    def runs(self, experiment_id: int, status: str | None = None) -> list[RunRecord]:
        """The runs of an experiment (optionally of one status), by run id."""
        query = select(RunModel).where(RunModel.experiment_id == experiment_id)
        if status is not None:
            query = query.where(RunModel.status == status)
        with self._read() as session:
            return [_run_record(row) for row in session.scalars(query.order_by(RunModel.run_id))]

    def snapshots(self, run_id: int) -> np.ndarray:
        """A run's snapshots as a structured array of ``SNAPSHOT_DTYPE``, by cycle then robot.

        ``blocked_cycles`` is -1 in runs stored before schema revision 0004 (not recorded),
        ``matings`` and ``genome_bytes`` are -1 in runs stored before revision 0005.
        """
        from marbctl.engine.result import SNAPSHOT_DTYPE

        names = SNAPSHOT_DTYPE.names or ()
        with self._read() as session:
            rows = (
                session.connection()
                .exec_driver_sql(
                    f"SELECT {', '.join(names)} FROM snapshots WHERE run_id = ? "
                    "ORDER BY cycle, robot",
                    (run_id,),
                )
                .all()
            )
        stored = names.index("stored_fitness")
        # SQLite stores NaN as NULL; the engine's "nothing stored" is NaN. Runs stored before
        # revision 0004 have no blocked-cycles count, before 0005 no genome traffic: -1 there.
        missing: dict[int, float] = {stored: np.nan}
        missing.update(
            (names.index(name), -1) for name in ("blocked_cycles", "matings", "genome_bytes")
        )
        fixed = [
            tuple(
                missing[i] if value is None and i in missing else value for i, value in enumerate(r)
            )
            for r in rows
        ]
        return np.array(fixed, dtype=SNAPSHOT_DTYPE)

    def automata(self, run_id: int, kind: str | None = None) -> list[StoredAutomaton]:
        """A run's stored automata (optionally of one kind), by robot then kind."""
        query = select(AutomatonModel).where(AutomatonModel.run_id == run_id)
        if kind is not None:
            query = query.where(AutomatonModel.kind == kind)
        with self._read() as session:
            rows = session.scalars(query.order_by(AutomatonModel.robot, AutomatonModel.kind))
            return [
                StoredAutomaton(
                    row.run_id,
                    row.robot,
                    row.kind,
                    row.automaton_json,
                    row.fitness,
                    row.behaviour_group,
                )
                for row in rows
            ]


def _dead_coordinators(
    session: Session, experiment_id: int | None, stale_after_s: float
) -> list[str]:
    """Coordinators holding running runs (of one experiment, or any) that are no longer alive.

    Dead: stopped, silent for longer than ``stale_after_s``, or on this host without a process.
    """
    host = socket.gethostname()
    cutoff = utcnow() - timedelta(seconds=stale_after_s)
    query = (
        select(CoordinatorModel)
        .join(RunModel, RunModel.coordinator_id == CoordinatorModel.coordinator_id)
        .where(RunModel.status == "running")
        .distinct()
    )
    if experiment_id is not None:
        query = query.where(RunModel.experiment_id == experiment_id)
    return [
        holder.coordinator_id
        for holder in session.scalars(query)
        if holder.stopped_at is not None
        or holder.heartbeat_at < cutoff
        or (holder.host == host and not _pid_alive(holder.pid))
    ]


def _update(session: Session, statement: Any) -> int:
    """Execute an UPDATE and return the number of rows it changed."""
    result = cast("CursorResult[Any]", session.execute(statement))
    return result.rowcount


def _provenance_values(provenance: Provenance) -> dict[str, Any]:
    return {
        "marbctl_version": provenance.marbctl_version,
        "git_commit": provenance.git_commit,
        "host": provenance.host,
        "python_version": provenance.python_version,
        "numpy_version": provenance.numpy_version,
        "numba_version": provenance.numba_version,
    }
