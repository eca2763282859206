"""The SQLAlchemy tables of the results store (the interface documented in docs/database.md).

Every change here needs an Alembic revision in ``migrations/versions/``; a test compares these
models with the schema the migrations build.
"""

from __future__ import annotations

from collections.abc import Iterable
from datetime import datetime
from typing import Literal, get_args

from sqlalchemy import (
    Boolean,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    Index,
    Integer,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

#: A run's status; the statuses in the order a run goes through them.
RunStatus = Literal["pending", "running", "finished", "failed", "killed"]
RUN_STATUSES: tuple[RunStatus, ...] = get_args(RunStatus)

#: The kinds of stored automaton: a robot's final genome and its stored Memory Genome.
AutomatonKind = Literal["final", "memory"]
AUTOMATON_KINDS: tuple[AutomatonKind, ...] = get_args(AutomatonKind)


def _one_of(column: str, values: Iterable[str]) -> str:
    """The SQL of a check that ``column`` holds one of ``values``."""
    return f"{column} IN ({', '.join(repr(value) for value in values)})"


class StoreBase(DeclarativeBase):
    """Declarative base of the store's tables."""


class ExperimentModel(StoreBase):
    """One experiment file registered in the database."""

    __tablename__ = "experiments"

    experiment_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    file_path: Mapped[str] = mapped_column(Text)
    file_text: Mapped[str] = mapped_column(Text)
    fingerprint: Mapped[str] = mapped_column(String(64))
    seeds: Mapped[int] = mapped_column(Integer)
    base_seed: Mapped[int] = mapped_column(Integer)
    settings_json: Mapped[str] = mapped_column(Text)
    grid_json: Mapped[str] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(DateTime)


class CoordinatorModel(StoreBase):
    """One ``marbctl run`` process; its heartbeat tells whether its running runs are alive."""

    __tablename__ = "coordinators"

    coordinator_id: Mapped[str] = mapped_column(String(36), primary_key=True)
    host: Mapped[str] = mapped_column(String(255))
    pid: Mapped[int] = mapped_column(Integer)
    executor: Mapped[str] = mapped_column(String(20))
    started_at: Mapped[datetime] = mapped_column(DateTime)
    heartbeat_at: Mapped[datetime] = mapped_column(DateTime)
    stopped_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)


class RunModel(StoreBase):
    """One run: a cell of an experiment and a replicate, with its status and results."""

    __tablename__ = "runs"
    __table_args__ = (
        UniqueConstraint("experiment_id", "cell", "replicate", name="uq_runs_cell_replicate"),
        CheckConstraint(
            _one_of("status", RUN_STATUSES),
            name="ck_runs_status",
        ),
        Index("ix_runs_experiment_status", "experiment_id", "status"),
    )

    run_id: Mapped[int] = mapped_column(Integer, primary_key=True)
    experiment_id: Mapped[int] = mapped_column(
        ForeignKey("experiments.experiment_id", ondelete="CASCADE")
    )
    cell: Mapped[int] = mapped_column(Integer)
    replicate: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    memory_genome: Mapped[bool] = mapped_column(Boolean)
    task: Mapped[str] = mapped_column(String(32))
    recombination: Mapped[str] = mapped_column(String(32))
    parents: Mapped[int] = mapped_column(Integer)
    cell_json: Mapped[str] = mapped_column(Text)
    settings_json: Mapped[str] = mapped_column(Text)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    coordinator_id: Mapped[str | None] = mapped_column(
        ForeignKey("coordinators.coordinator_id", ondelete="SET NULL"), nullable=True
    )
    created_at: Mapped[datetime] = mapped_column(DateTime)
    started_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    finished_at: Mapped[datetime | None] = mapped_column(DateTime, nullable=True)
    duration_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    marbctl_version: Mapped[str | None] = mapped_column(String(40), nullable=True)
    git_commit: Mapped[str | None] = mapped_column(String(40), nullable=True)
    host: Mapped[str | None] = mapped_column(String(255), nullable=True)
    python_version: Mapped[str | None] = mapped_column(String(40), nullable=True)
    numpy_version: Mapped[str | None] = mapped_column(String(40), nullable=True)
    numba_version: Mapped[str | None] = mapped_column(String(40), nullable=True)
    successful_robots: Mapped[int | None] = mapped_column(Integer, nullable=True)
    robots: Mapped[int | None] = mapped_column(Integer, nullable=True)
    mean_fitness: Mapped[float | None] = mapped_column(Float, nullable=True)
    successful: Mapped[bool | None] = mapped_column(Boolean, nullable=True)


class SnapshotModel(StoreBase):
    """One robot at one recorded cycle (the engine's ``SNAPSHOT_DTYPE``)."""

    __tablename__ = "snapshots"
    # Without a rowid the primary key is the table's b-tree: no second index on 2,080 rows a run.
    __table_args__ = {"sqlite_with_rowid": False}

    run_id: Mapped[int] = mapped_column(
        ForeignKey("runs.run_id", ondelete="CASCADE"), primary_key=True
    )
    cycle: Mapped[int] = mapped_column(Integer, primary_key=True)
    robot: Mapped[int] = mapped_column(Integer, primary_key=True)
    fitness: Mapped[float] = mapped_column(Float)
    stored_fitness: Mapped[float | None] = mapped_column(Float, nullable=True)
    states: Mapped[int] = mapped_column(Integer)
    transitions: Mapped[int] = mapped_column(Integer)
    reachable: Mapped[int] = mapped_column(Integer)
    x: Mapped[float] = mapped_column(Float)
    y: Mapped[float] = mapped_column(Float)
    heading: Mapped[float] = mapped_column(Float)
    collisions: Mapped[int] = mapped_column(Integer)
    gate_passes: Mapped[int] = mapped_column(Integer)
    moving_cycles: Mapped[int] = mapped_column(Integer)
    # Cycles with a blocked step, whatever the collision_count rule; NULL for runs stored before
    # schema revision 0004.
    blocked_cycles: Mapped[int | None] = mapped_column(Integer, nullable=True)
    # Reproductions the robot received a child in, and the bytes of genome it received for them;
    # NULL for runs stored before schema revision 0005.
    matings: Mapped[int | None] = mapped_column(Integer, nullable=True)
    genome_bytes: Mapped[int | None] = mapped_column(Integer, nullable=True)


class AutomatonModel(StoreBase):
    """A robot's final genome or stored Memory Genome at the end of a run, as automaton JSON."""

    __tablename__ = "automata"
    # A rowid table (revision 0003): an automaton's JSON is often larger than a twentieth of a
    # page, and such rows pack badly in a WITHOUT ROWID b-tree.
    __table_args__ = (CheckConstraint(_one_of("kind", AUTOMATON_KINDS), name="ck_automata_kind"),)

    run_id: Mapped[int] = mapped_column(
        ForeignKey("runs.run_id", ondelete="CASCADE"), primary_key=True
    )
    robot: Mapped[int] = mapped_column(Integer, primary_key=True)
    kind: Mapped[str] = mapped_column(String(8), primary_key=True)
    automaton_json: Mapped[str] = mapped_column(Text)
    fitness: Mapped[float] = mapped_column(Float)
    # The behaviour group of a final genome (marbctl.report.groups); NULL for Memory Genomes and
    # for runs stored before schema revision 0002.
    behaviour_group: Mapped[str | None] = mapped_column(String(32), nullable=True)
