"""``cmpdb audit``: who changed access and deleted CMPs, read from a database (as ``cmpdb
keys`` does) or from a service (``--url``, an admin key)."""

from __future__ import annotations

from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

from server.cli.local.keys import DatabaseUrlOpt, open_database
from server.cli.output import data_row, print_table
from server.cli.remote.client import connect

console = Console()


def audit(
    limit: Annotated[int, typer.Option(min=1, help="How many events, newest first.")] = 50,
    database_url: DatabaseUrlOpt = None,
    url: Annotated[
        str | None,
        typer.Option(
            "--url",
            envvar="CMPDB_URL",
            help="Read GET /api/v1/audit of the service here (an admin key) instead of a database.",
        ),
    ] = None,
    api_key: Annotated[
        str | None, typer.Option("--api-key", envvar="CMPDB_API_KEY", help="An admin key.")
    ] = None,
) -> None:
    """Who created or revoked keys and deleted CMPs, and when: from the database
    (--database-url, CMPDB_DATABASE_URL), or from the service at --url (CMPDB_URL)."""
    if url is not None and database_url is None:
        with connect(url, api_key) as client:
            events: list[Any] = list(client.list_audit(limit=limit).data)
    else:
        from db.repository.access import list_events

        with open_database(database_url, create=False) as database, database.read() as session:
            events = list(list_events(session, limit=limit))
    table = Table("id", "at", "actor", "action", "target", "detail")
    for e in events:
        detail = ", ".join(f"{k}={v}" for k, v in e.detail.items())
        at = e.at.isoformat(timespec="seconds")
        data_row(table, e.id, at, e.actor, e.action, e.target, detail)
    print_table(console, table)
