"""Alembic migrations agree with the models, upgrade idempotently, and set up SQLite right."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text

from db.base import Base
from db.engine import SQLITE_BUSY_TIMEOUT_MS, Database
from db.migrate import alembic_config, current_revision, downgrade, upgrade


def test_models_and_migrations_agree(db_url: str) -> None:
    # db_url was built by `upgrade`, never by create_all: any model change without a
    # migration shows up here as a difference.
    database = Database.connect(db_url)
    try:
        with database.engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            diff = compare_metadata(context, Base.metadata)
    finally:
        database.close()
    assert diff == []


def test_upgrade_is_idempotent_and_reaches_head(fresh_db_url, db_url: str) -> None:
    backend = db_url.split(":", 1)[0].split("+", 1)[0]
    database = Database.connect(fresh_db_url(backend))
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    try:
        assert current_revision(database.engine) is None
        upgrade(database.engine)
        upgrade(database.engine)  # a second start finds nothing to do
        assert current_revision(database.engine) == head
        tables = set(inspect(database.engine).get_table_names())
        assert {"robots", "cmps", "jobs", "job_iterations"} <= tables
        downgrade(database.engine, "base")  # downgrade drops everything it created
        assert set(inspect(database.engine).get_table_names()) <= {"alembic_version"}
    finally:
        database.close()


def test_sqlite_connection_settings(fresh_db_url) -> None:
    database = Database.connect(fresh_db_url("sqlite"))
    try:
        with database.engine.connect() as connection:
            pragma = {
                name: connection.execute(text(f"PRAGMA {name}")).scalar()
                for name in ("journal_mode", "foreign_keys", "busy_timeout", "synchronous")
            }
    finally:
        database.close()
    assert pragma == {
        "journal_mode": "wal",
        "foreign_keys": 1,
        "busy_timeout": SQLITE_BUSY_TIMEOUT_MS,
        "synchronous": 2,  # FULL
    }
