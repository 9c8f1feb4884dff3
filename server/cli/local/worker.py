"""``cmpdb worker``: a procrastinate worker of the team-shared database (team mode)."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.console import Console

console = Console()


def worker(
    database_url: Annotated[
        str | None, typer.Option(help="PostgreSQL URL (default: CMPDB_DATABASE_URL).")
    ] = None,
    concurrency: Annotated[int, typer.Option(help="Jobs run at once by this process.")] = 1,
    burst: Annotated[bool, typer.Option(help="Exit when the queue is empty.")] = False,
    log_level: Annotated[
        str | None, typer.Option(help="Log level (default: CMPDB_LOG_LEVEL or INFO).")
    ] = None,
    log_json: Annotated[
        bool | None,
        typer.Option("--log-json/--log-text", help="One JSON object per log line."),
    ] = None,
) -> None:
    """Take learning jobs from the PostgreSQL queue until stopped."""
    from server.jobs.priority import lower_priority
    from server.settings import Settings, redacted_url

    settings = Settings()
    # Below the API on shared cores, as embedded workers are (CMPDB_JOB_NICE).
    lower_priority(settings.job_nice)
    from db.engine import Database
    from db.migrate import upgrade
    from server.jobs.distributed import run_worker
    from server.logs import configure_logging

    configure_logging(
        (log_level or settings.log_level).upper(),
        json=settings.log_json if log_json is None else log_json,
    )
    url = database_url or settings.database_url
    if not url.startswith(("postgresql", "postgres")):  # before anything is created
        console.print(
            f"cmpdb worker takes jobs from a PostgreSQL queue, not {redacted_url(url)}: set "
            "CMPDB_DATABASE_URL or --database-url (the embedded default needs no worker)",
            style="red",
            markup=False,
        )
        raise typer.Exit(1)
    database = Database.connect(url)
    try:
        upgrade(database.engine)
    finally:
        database.close()
    console.print(f"cmpdb worker on {redacted_url(url)} (concurrency {concurrency})")
    run_worker(url, concurrency=concurrency, wait=not burst)
