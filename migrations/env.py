"""Alembic environment of the results store, configured in code by marbctl.store.migration.

The caller passes an open connection in ``config.attributes["connection"]``; offline mode
(``--sql``) renders the statements for the URL in ``sqlalchemy.url``. Batch mode is on because
SQLite alters most tables only by re-creating them.
"""

from __future__ import annotations

from alembic import context

from marbctl.store.models import StoreBase

config = context.config
target_metadata = StoreBase.metadata


def run_offline() -> None:
    """Render the migration as SQL text without a database."""
    context.configure(
        url=config.get_main_option("sqlalchemy.url"),
        target_metadata=target_metadata,
        render_as_batch=True,
        literal_binds=True,
    )
    with context.begin_transaction():
        context.run_migrations()


def run_online() -> None:
    """Migrate through the connection given by the caller, or one made from the URL."""
    connection = config.attributes.get("connection")
    if connection is None:
        from pathlib import Path

        from marbctl.store.connection import make_engine

        url = config.get_main_option("sqlalchemy.url") or ""
        engine = make_engine(Path(url.removeprefix("sqlite:///")), foreign_keys=False)
        with engine.connect() as own:
            _migrate(own)
            own.commit()
        engine.dispose()
    else:
        _migrate(connection)


def _migrate(connection: object) -> None:
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=True,
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()


if context.is_offline_mode():
    run_offline()
else:
    run_online()
