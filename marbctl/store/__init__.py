"""The SQLite results store: SQLAlchemy tables, migrations and the storage API."""
