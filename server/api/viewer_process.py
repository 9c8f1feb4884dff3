"""The live view in its own process, reading the jobs tables.

viser's server threads (polling, 40 Hz pose updates, trajectory decoding) would share the
API process's GIL and lengthen request latency while a job streams
(docs/decisions/viewer-process.md). In a child process they cost the API
nothing; the child stops when the API's end of the pipe closes. It listens on loopback only:
browsers reach it through the API's key-checked proxy (server.api.viewer_proxy).
"""

from __future__ import annotations

import logging
import multiprocessing
from multiprocessing.connection import Connection

from server.extras import install_hint, installed
from server.settings import Settings

log = logging.getLogger(__name__)
START_TIMEOUT_S = 60.0
LOOPBACK = "127.0.0.1"


def _serve(database_url: str, host: str, port: int, conn: Connection) -> None:
    from db.engine import Database
    from web_viewer.app import LiveView
    from web_viewer.database import DatabaseViewerProvider

    database = Database.connect(database_url)
    view = LiveView(DatabaseViewerProvider(database), host=host, port=port).start()
    conn.send(view.url)
    try:
        while True:  # until the parent exits or closes the pipe
            if conn.poll(1.0):
                conn.recv()
    except (EOFError, OSError):
        pass
    finally:
        view.stop()
        database.close()


class ViewerProcess:
    def __init__(self, settings: Settings) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve,
            # loopback whatever the API's host: viser has no key check, the API's proxy does
            args=(settings.database_url, LOOPBACK, settings.viewer_port, child),
            name="cmpdb-viewer",
            daemon=True,
        )
        self._process.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self.stop()
            raise RuntimeError("the live view did not start")
        self.url: str = self._conn.recv()

    def alive(self) -> bool:
        return self._process.is_alive()

    def stop(self) -> None:
        self._conn.close()
        self._process.join(timeout=5.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(timeout=5.0)


def start_viewer_process(settings: Settings) -> ViewerProcess | None:
    """The live view on ``settings.viewer_port`` (viser takes the next free port if it is
    taken: read ``.url``), or None when the port is 0."""
    if settings.viewer_port == 0:
        return None
    if not installed("viser"):  # the child would fail only after START_TIMEOUT_S
        log.warning("live view: off, viser is not installed: %s", install_hint("viewer"))
        return None
    view = ViewerProcess(settings)
    log.info("live view at %s", view.url)
    return view
