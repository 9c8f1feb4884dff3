"""``cmpdb serve``: the REST service (what ``make run`` calls)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:
    from server.settings import Settings

console = Console()
LogLevelOpt = Annotated[
    str | None,
    typer.Option(help="Log level: DEBUG, INFO, WARNING, ERROR (default: CMPDB_LOG_LEVEL or INFO)."),
]
LogJsonOpt = Annotated[
    bool | None,
    typer.Option("--log-json/--log-text", help="One JSON object per log line (CMPDB_LOG_JSON)."),
]


def serve(
    host: Annotated[str | None, typer.Option(help="Interface to bind.")] = None,
    port: Annotated[int | None, typer.Option(help="API port.")] = None,
    database_url: Annotated[str | None, typer.Option(help="SQLAlchemy database URL.")] = None,
    viewer_port: Annotated[int | None, typer.Option(help="Port of the live 3D view.")] = None,
    log_level: LogLevelOpt = None,
    log_json: LogJsonOpt = None,
) -> None:
    """Start the REST service (what `make run` calls)."""
    import uvicorn

    from server.api.main import create_app
    from server.logs import configure_logging, log_fatal_signals
    from server.settings import VAR_DIR, Settings, redacted_url

    overrides = {
        key: value
        for key, value in {
            "host": host,
            "port": port,
            "database_url": database_url,
            "viewer_port": viewer_port,
            "log_level": log_level.upper() if log_level else None,
            "log_json": log_json,
        }.items()
        if value is not None
    }
    settings = Settings(**overrides)  # type: ignore[arg-type]
    configure_logging(settings.log_level, json=settings.log_json)
    log_fatal_signals()  # a SIGBUS (SQLite's -shm map) or SIGSEGV is logged, not silent
    if settings.database_url.startswith("sqlite:///"):
        VAR_DIR.mkdir(exist_ok=True)
    _check_access_or_exit(settings)
    api_app = create_app(settings)
    base = f"http://{settings.host}:{settings.port}"
    console.print(f"[bold]cmpdb[/bold] API      {base}/api/v1")
    console.print(f"           API docs {base}/api/v1/docs")
    console.print(f"           database {redacted_url(settings.database_url)}")
    # Our logging configuration, not uvicorn's; the request middleware logs each request.
    uvicorn.run(
        api_app,
        host=settings.host,
        port=settings.port,
        log_config=None,
        log_level=settings.log_level.lower(),
        access_log=False,
    )


def _check_access_or_exit(settings: Settings) -> None:
    """Refuse, before anything listens, to serve beyond loopback without an API key."""
    from db.engine import Database
    from db.migrate import upgrade
    from server.access import AccessRuleError, check_access

    database = Database.connect(settings.database_url)
    try:
        upgrade(database.engine)
        check_access(settings, database)
    except (AccessRuleError, ValueError) as exc:
        console.print(f"cmpdb serve: {exc}", style="red", markup=False)
        raise typer.Exit(2) from None
    finally:
        database.close()
