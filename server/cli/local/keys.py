"""``cmpdb keys create|list|revoke``: the API keys of a database (team mode).

They work on the database directly, as ``cmpdb db upgrade`` does: whoever can reach the
database is its administrator, and this is how the first key of a deployment is made.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from db.engine import Database
from server.cli.output import data_row, print_table

console = Console()
DatabaseUrlOpt = Annotated[
    str | None, typer.Option(help="SQLAlchemy database URL (default: CMPDB_DATABASE_URL).")
]


@contextmanager
def open_database(database_url: str | None, *, create: bool = True) -> Iterator[Database]:
    """The database, migrated; ``create=False``: a missing SQLite file is an error (a read
    must not leave an empty database behind)."""
    from db.migrate import upgrade
    from server.settings import VAR_DIR, Settings

    url = database_url or Settings().database_url
    if url.startswith("sqlite:///"):
        path = Path(url.removeprefix("sqlite:///"))
        if not create and not path.exists():
            raise _fail(f"no database at {path}: give --database-url, or --url for a service")
        VAR_DIR.mkdir(exist_ok=True)
    database = Database.connect(url)
    try:
        upgrade(database.engine)
        yield database
    finally:
        database.close()


def _fail(message: str) -> typer.Exit:
    console.print(message, style="red", markup=False)
    return typer.Exit(1)


def create(
    name: Annotated[str, typer.Option(help="Unique name: who holds the key.")],
    role: Annotated[str, typer.Option(help="reader, writer or admin.")],
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Make a key and print it. It is shown this once; only its hash is stored."""
    from pydantic import ValidationError

    from db.errors import DuplicateNameError
    from db.models import Role
    from server.access import cli_actor, create_key
    from server.api.schemas.access import KeyCreate

    try:
        body = KeyCreate(name=name, role=role)  # type: ignore[arg-type]
    except ValidationError as exc:
        problems = "; ".join(f"--{e['loc'][0]}: {e['msg']}" for e in exc.errors())
        raise _fail(f"cmpdb keys create: {problems}") from None
    with open_database(database_url) as database:
        try:
            with database.transaction() as session:
                key, _ = create_key(
                    session, name=body.name, role=Role(body.role), actor=cli_actor()
                )
        except DuplicateNameError as exc:
            raise _fail(f"cmpdb keys create: {exc}") from None
    console.print(f"{body.role} key {body.name!r} created. It is shown this once:", markup=False)
    print(key)  # plain stdout, no wrapping: KEY=$(cmpdb keys create ... | tail -n 1)


def list_keys(database_url: DatabaseUrlOpt = None) -> None:
    """Every key, revoked ones included (never the keys themselves)."""
    from db.repository.access import list_keys as all_keys

    with open_database(database_url) as database, database.read() as session:
        records = all_keys(session)
    table = Table("id", "name", "role", "created", "by", "revoked")
    for r in records:
        revoked = r.revoked_at.isoformat(timespec="seconds") if r.revoked_at else ""
        created = r.created_at.isoformat(timespec="seconds")
        data_row(table, r.id, r.name, r.role, created, r.created_by, revoked)
    print_table(console, table)


def revoke(
    key: Annotated[str, typer.Argument(help="The key's name or id.")],
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Revoke a key: servers refuse it within 10 s."""
    from db.errors import RecordNotFoundError
    from db.repository.access import revoke_key
    from server.access import cli_actor

    with open_database(database_url) as database:
        try:
            with database.transaction() as session:
                record = revoke_key(session, name_or_id=key, actor=cli_actor())
                name = record.name
        except RecordNotFoundError as exc:
            raise _fail(f"cmpdb keys revoke: {exc}") from None
    console.print(f"key {name!r} revoked", markup=False)
