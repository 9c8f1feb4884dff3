"""Whether the database answers (GET /health and /ready): the one trivial query."""

from __future__ import annotations

from sqlalchemy import text

from db.engine import Database


def ping(database: Database) -> None:
    """Raise the driver's error unless the database answers ``SELECT 1``."""
    with database.engine.connect() as connection:
        connection.execute(text("SELECT 1"))
