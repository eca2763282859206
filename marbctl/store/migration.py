"""Schema revisions: find the Alembic scripts, check a database's revision, upgrade it.

Alembic is configured in code, so no ``alembic.ini`` is needed. The scripts live in the
repository's top-level ``migrations/`` and are packaged into the wheel as ``marbctl/migrations``;
both places are searched, the packaged one first.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from alembic.util import CommandError
from sqlalchemy import Connection, inspect, text

from marbctl.errors import MarbctlError
from marbctl.store.connection import make_engine


class StoreError(MarbctlError, RuntimeError):
    """A results database that cannot be used as it is."""


class MigrationsNotFoundError(StoreError):
    """The Alembic scripts are not installed next to the package."""


class SchemaOutdatedError(StoreError):
    """A database at an older schema revision; ``marbctl db upgrade`` brings it to head."""


class SchemaUnknownError(StoreError):
    """A database at a revision this marbctl does not know (made by a newer version)."""


class NotAStoreError(StoreError):
    """A SQLite file with tables but without marbctl's revision table."""


class IntegrityCheckError(StoreError):
    """A migration left rows that break a foreign key."""


def migrations_dir() -> Path:
    """The directory of the Alembic scripts (``env.py``, ``versions/``).

    Raises:
        MigrationsNotFoundError: neither the packaged nor the repository copy exists.
    """
    package = Path(__file__).resolve().parent.parent
    for candidate in (package / "migrations", package.parent / "migrations"):
        if (candidate / "env.py").is_file():
            return candidate
    raise MigrationsNotFoundError(
        f"no Alembic scripts at {package / 'migrations'} or {package.parent / 'migrations'}; "
        "reinstall marbctl"
    )


def alembic_config(path: Path | None = None) -> Config:
    """An Alembic configuration for the store at ``path`` (the URL matters only offline)."""
    config = Config()
    config.set_main_option("script_location", str(migrations_dir()))
    if path is not None:
        # The configuration is an INI file in memory: '%' starts an interpolation there.
        config.set_main_option("sqlalchemy.url", f"sqlite:///{path}".replace("%", "%%"))
    return config


def head_revision() -> str:
    """The newest schema revision this marbctl knows."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    if head is None:
        raise MigrationsNotFoundError(f"no revisions in {migrations_dir() / 'versions'}")
    return head


def known_revisions() -> list[str]:
    """Every revision of the scripts, oldest first."""
    scripts = ScriptDirectory.from_config(alembic_config())
    return [script.revision for script in reversed(list(scripts.walk_revisions()))]


def current_revision(connection: Connection) -> str | None:
    """The database's revision, None for a database without marbctl tables.

    Raises:
        NotAStoreError: the file has tables but no revision table.
    """
    revision = MigrationContext.configure(connection).get_current_revision()
    if revision is None:
        tables = [
            name for name in inspect(connection).get_table_names() if name != "alembic_version"
        ]
        if tables:
            raise NotAStoreError(
                f"the database has tables ({', '.join(sorted(tables)[:5])}) but no marbctl "
                "schema revision; it is not a marbctl results database"
            )
    return revision


def upgrade_command(path: Path) -> str:
    """The shell command that upgrades the store at ``path``."""
    return f"marbctl db upgrade --db {path}"


def check_revision(path: Path, revision: str | None) -> None:
    """Refuse a database that is not at head.

    Raises:
        SchemaOutdatedError: an older revision, with the upgrade command to run.
        SchemaUnknownError: a revision this marbctl does not know.
    """
    head = head_revision()
    if revision == head:
        return
    if revision in known_revisions():
        raise SchemaOutdatedError(
            f"{path} is at schema revision {revision}, this marbctl needs {head}; "
            f"back the file up, then upgrade it with: {upgrade_command(path)}"
        )
    raise SchemaUnknownError(
        f"{path} is at schema revision {revision!r}, unknown to this marbctl (head {head}); "
        "it was written by a newer marbctl, use that version"
    )


def upgrade(path: Path, revision: str = "head") -> tuple[str | None, str]:
    """Migrate the store at ``path`` (created if missing) to ``revision``, in one transaction.

    The migration holds the write lock from its start (``BEGIN IMMEDIATE``) to its commit, so two
    processes creating the same new database do not both build it, and no reader ever sees a
    revision between the old one and the new (Alembic would commit after each revision, SQLite
    DDL being non-transactional to it, unless it runs inside the caller's transaction).

    Returns:
        The revisions before and after.

    Raises:
        IntegrityCheckError: the migrated rows break a foreign key.
        NotAStoreError: the file is some other SQLite database.
        SchemaUnknownError: the file is at a revision this marbctl does not know.
    """
    engine = make_engine(path, foreign_keys=False)
    try:
        with engine.connect() as connection:
            before = current_revision(connection)
            connection.rollback()
            if before is not None and before not in known_revisions():
                check_revision(path, before)
            config = alembic_config(path)
            writer = connection.execution_options(marbctl_begin="IMMEDIATE")
            config.attributes["connection"] = writer
            with writer.begin():
                try:
                    command.upgrade(config, revision)
                except CommandError as error:
                    raise StoreError(f"cannot upgrade {path} to {revision!r}: {error}") from None
            problems = connection.execute(text("PRAGMA foreign_key_check")).fetchall()
            after = current_revision(connection)
            connection.rollback()
        if problems:
            raise IntegrityCheckError(
                f"after upgrading {path}, {len(problems)} rows break a foreign key "
                f"(first: table {problems[0][0]}, rowid {problems[0][1]})"
            )
    finally:
        engine.dispose()
    return before, after or revision
