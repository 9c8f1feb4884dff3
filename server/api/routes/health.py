from __future__ import annotations

import asyncio
import math
import time
from dataclasses import dataclass

from fastapi import APIRouter, Request, Response
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from db.repository.health import ping
from server import __version__
from server.api import viewer_proxy
from server.api.schemas.health import CheckPublic, HealthPublic, ReadyPublic

router = APIRouter(tags=["health"])


#: How long a database check stands for the next health requests [s].
HEALTH_DB_CHECK_S = 1.0
#: An answer older than this is not given: the request waits for a fresh check [s].
HEALTH_DB_STALE_S = 10.0


@dataclass
class DatabaseProbe:
    """``SELECT 1`` at most once per ``HEALTH_DB_CHECK_S``, answered from the last check.

    Under a load of health checks the answer is at most that old (plus one check), and a
    request never waits for a check unless the last one is older than ``HEALTH_DB_STALE_S``
    (a first request, or an idle service): the check runs in a worker thread, which under
    load waits for the GIL behind the event loop, and a health request queued behind it
    waited for it (docs/decisions/health-probe.md).
    """

    checked_at: float = -math.inf
    answers: bool = True
    _running: asyncio.Task[None] | None = None

    async def check(self, database: Database) -> bool:
        age_s = time.monotonic() - self.checked_at
        if age_s >= HEALTH_DB_CHECK_S and self._running is None:
            self._running = asyncio.create_task(self._probe(database))
        if age_s >= HEALTH_DB_STALE_S and self._running is not None:
            await asyncio.shield(self._running)
        return self.answers

    async def _probe(self, database: Database) -> None:
        try:
            self.answers = await run_in_threadpool(_answers, database)
            self.checked_at = time.monotonic()
        finally:
            self._running = None


def _answers(database: Database) -> bool:
    try:
        ping(database)
    except Exception:  # any driver error means the same to a client: no database
        return False
    return True


@router.get("/health")
async def read_health(request: Request, response: Response) -> HealthPublic:
    state = request.app.state
    backend = state.settings.database_url.split(":", 1)[0].split("+", 1)[0]
    viewer_url = viewer_proxy.public_url(request)
    status = "ok"
    database = getattr(state, "db", None)
    if database is not None:
        probe = getattr(state, "health_probe", None)
        if probe is None:
            probe = state.health_probe = DatabaseProbe()
        if not await probe.check(database):
            status = "degraded"
            response.status_code = 503
    return HealthPublic(status=status, version=__version__, database=backend, viewer_url=viewer_url)


@router.get("/ready", responses={503: {"model": ReadyPublic}})
def read_readiness(request: Request, response: Response) -> ReadyPublic:
    """Readiness: the database answers, submitted jobs will run, the live view is up."""
    state = request.app.state
    checks: dict[str, CheckPublic] = {}
    try:
        ping(state.db)
        checks["database"] = CheckPublic(ok=True, detail="answers")
    except Exception as exc:
        checks["database"] = CheckPublic(ok=False, detail=f"no answer: {type(exc).__name__}")
    ok, detail = state.runner.ready()
    checks["jobs"] = CheckPublic(ok=ok, detail=detail)
    view = getattr(state, "viewer", None)
    if state.settings.viewer_upstream is not None:  # a live view of its own: does it answer?
        ok, detail = viewer_proxy.check_upstream(state.settings.viewer_upstream)
        checks["viewer"] = CheckPublic(ok=ok, detail=detail)
    elif view is None:
        checks["viewer"] = CheckPublic(ok=True, detail="off (viewer_port 0)")
    else:
        alive = view.alive()
        checks["viewer"] = CheckPublic(ok=alive, detail=view.url if alive else "process exited")
    every = all(check.ok for check in checks.values())
    if not every:
        response.status_code = 503
    return ReadyPublic(status="ready" if every else "not ready", checks=checks)
