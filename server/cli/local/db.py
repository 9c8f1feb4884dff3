"""``cmpdb db upgrade|current|downgrade``: bring the schema up to date, say where it is, and
go back."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:
    from db.engine import Database

console = Console()
errors = Console(stderr=True)
DatabaseUrlOpt = Annotated[
    str | None, typer.Option(help="SQLAlchemy database URL (default: CMPDB_DATABASE_URL).")
]


@contextmanager
def _database(database_url: str | None) -> Iterator[tuple[Database, str]]:
    """The database and its URL (passwords hidden); its errors end the command."""
    from alembic.util import CommandError
    from sqlalchemy.exc import SQLAlchemyError

    from db.engine import Database
    from server.settings import Settings, redacted_url

    url = database_url or Settings().database_url
    shown = redacted_url(url)
    try:
        database = Database.connect(url)
        try:
            yield database, shown
        finally:
            database.close()
    except (CommandError, SQLAlchemyError, ValueError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        errors.print(f"error: {shown}: {message}", style="red", markup=False)
        raise typer.Exit(1) from None


def upgrade(
    database_url: Annotated[str | None, typer.Option(help="SQLAlchemy database URL.")] = None,
    revision: Annotated[str, typer.Option(help="Alembic revision to reach.")] = "head",
) -> None:
    """Bring the database schema up to date (the service also does it at start)."""
    # Not through _database: a bad URL ends as any unexpected error does (root.last_resort).
    from db.engine import Database
    from db.migrate import current_revision
    from db.migrate import upgrade as migrate_up
    from server.settings import Settings, redacted_url

    settings = Settings(database_url=database_url) if database_url else Settings()
    database = Database.connect(settings.database_url)
    try:
        migrate_up(database.engine, revision)
        reached = current_revision(database.engine)
        console.print(f"database {redacted_url(settings.database_url)} at revision {reached}")
    finally:
        database.close()


def head_revision() -> str | None:
    """The newest revision of the migrations shipped with this version of cmpdb."""
    from alembic.script import ScriptDirectory

    from db.migrate import alembic_config

    return ScriptDirectory.from_config(alembic_config()).get_current_head()


def current(database_url: DatabaseUrlOpt = None) -> None:
    """The schema revision of the database, and the newest one (head)."""
    from db.migrate import current_revision

    with _database(database_url) as (database, shown):
        reached = current_revision(database.engine)
    head = head_revision()
    state = "up to date" if reached == head else "behind: run `cmpdb db upgrade`"
    if reached is None:
        state = "empty: run `cmpdb db upgrade`"
    console.print(f"database {shown} at revision {reached}, head {head} ({state})", markup=False)


def downgrade(
    revision: Annotated[
        str,
        typer.Argument(help="Revision to go back to: e.g. 0005, `-- -1` (one step), base (none)."),
    ],
    yes: Annotated[bool, typer.Option("--yes", help="Confirm a downgrade to base.")] = False,
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Take the schema back to REVISION (tables and columns added later are dropped)."""
    from db.migrate import current_revision
    from db.migrate import downgrade as migrate_down

    if revision == "base" and not yes:
        errors.print(
            "error: base drops every table and all the data in them; add --yes", style="red"
        )
        raise typer.Exit(1)
    with _database(database_url) as (database, shown):
        migrate_down(database.engine, revision)
        reached = current_revision(database.engine)
    console.print(f"database {shown} at revision {reached}", markup=False)
