"""``cmpdb viewer``: the live 3D view alone, reading the jobs tables (team mode).

The API then proxies it at /viewer/ behind its key check (CMPDB_VIEWER_UPSTREAM). viser has
no key check of its own: a host beyond loopback must be one that only the API reaches, such
as an unpublished port of a compose network.
"""

from __future__ import annotations

import signal
import threading
from typing import Annotated

import typer
from rich.console import Console

console = Console()


def viewer(
    host: Annotated[
        str | None, typer.Option(help="Interface to bind (default: CMPDB_HOST or 127.0.0.1).")
    ] = None,
    port: Annotated[
        int | None, typer.Option(help="Port (default: CMPDB_VIEWER_PORT or 8080).")
    ] = None,
    database_url: Annotated[
        str | None, typer.Option(help="SQLAlchemy database URL (default: CMPDB_DATABASE_URL).")
    ] = None,
    log_level: Annotated[
        str | None, typer.Option(help="Log level (default: CMPDB_LOG_LEVEL or INFO).")
    ] = None,
) -> None:
    """Serve the live 3D view of the learning jobs until stopped (SIGINT or SIGTERM)."""
    from db.engine import Database
    from server.access import is_loopback
    from server.logs import configure_logging
    from server.settings import Settings, redacted_url
    from web_viewer.app import LiveView
    from web_viewer.database import DatabaseViewerProvider

    settings = Settings()
    configure_logging((log_level or settings.log_level).upper(), json=settings.log_json)
    host = host or settings.host
    port = settings.viewer_port if port is None else port
    url = database_url or settings.database_url
    database = Database.connect(url)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):  # docker stop sends SIGTERM
        signal.signal(signum, lambda *_: stop.set())
    view = LiveView(DatabaseViewerProvider(database), host=host, port=port).start()
    try:
        if port and view.get_port() != port:  # viser moves on to a free port; the API won't
            console.print(f"cmpdb viewer: port {port} is taken", style="red")
            raise typer.Exit(2)
        console.print(f"[bold]cmpdb[/bold] live view {view.url} on {redacted_url(url)}")
        if not is_loopback(host):
            console.print(
                "  no key check here: publish only the API (it proxies /viewer/ with "
                "CMPDB_VIEWER_UPSTREAM), never this port"
            )
        while not stop.wait(1.0):  # a timed wait: the signal handler runs meanwhile
            pass
    finally:
        view.stop()
        database.close()
