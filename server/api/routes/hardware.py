"""/jobs/{id}/claim and /jobs/{id}/executions: a robot client's side of a hardware job.

Thin over ``server.services.hardware``. Every request needs a writer key; after the claim,
the claim's token too. The router's lifespan runs the watch that interrupts the jobs of
silent robots (``Settings.hardware_timeout_s``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import AsyncIterator
from typing import Any

from fastapi import APIRouter, FastAPI, HTTPException
from starlette.concurrency import run_in_threadpool

from db.repository.cmp_queries import get_cmp
from db.repository.jobs import JobStateError
from server.api.auth import Writer
from server.api.convert import cmp_export
from server.api.deps import CatalogDep, SessionDep
from server.api.schemas.common import RowId, problem_responses
from server.api.schemas.hardware import (
    HardwareClaim,
    HardwareClaimed,
    HardwareClaimHeld,
    HardwareExecution,
    HardwareLog,
    HardwareLogResult,
)
from server.services import hardware as service
from server.services.hardware import ClaimError

log = logging.getLogger(__name__)


@contextlib.asynccontextmanager
async def _watch(app: FastAPI) -> AsyncIterator[None]:
    """Every few seconds, hardware jobs whose robot went silent become interrupted."""
    timeout_s = float(app.state.settings.hardware_timeout_s)

    async def loop() -> None:
        while True:
            await asyncio.sleep(min(5.0, timeout_s / 4))
            try:
                ids = await run_in_threadpool(
                    service.interrupt_silent, app.state.db, timeout_s=timeout_s
                )
            except Exception:  # a busy database: the next round tries again
                log.exception("hardware watch failed")
                continue
            if ids:
                log.warning("hardware jobs whose robot went silent: %s (interrupted)", ids)

    task = asyncio.create_task(loop())
    try:
        yield
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


router = APIRouter(prefix="/jobs", tags=["jobs"], lifespan=_watch)


def _refused(exc: Exception) -> HTTPException:
    if isinstance(exc, ClaimError):
        return HTTPException(403, str(exc))
    return HTTPException(409, str(exc))


@router.post("/{job_id}/claim", responses=problem_responses(403, 404, 409, 422))
def claim_job(
    job_id: RowId, body: HardwareClaim, principal: Writer, session: SessionDep
) -> HardwareClaimed:
    """A robot client takes a waiting hardware job; the reply's token holds it."""
    client = f"{principal.name}/{body.client}"
    try:
        token = service.claim_job(session, job_id=job_id, client=client)
    except JobStateError as exc:
        raise _refused(exc) from None
    session.commit()
    return HardwareClaimed(job_id=job_id, claim=token, client=client)


@router.post("/{job_id}/executions/next", responses=problem_responses(403, 404, 409, 422))
def next_execution(
    job_id: RowId,
    body: HardwareClaimHeld,
    _principal: Writer,
    session: SessionDep,
    catalog: CatalogDep,
) -> HardwareExecution:
    """What to run next: the CMP, the TP weights, the learning settings and e_c (a POST:
    it also tells the service that the robot is alive)."""
    try:
        spec: dict[str, Any] = service.next_execution(
            session, catalog.registry.load_robot, job_id=job_id, claim=body.claim
        )
    except (ClaimError, JobStateError) as exc:
        raise _refused(exc) from None
    export = cmp_export(get_cmp(session, cmp_id=spec.pop("cmp_id")))
    session.commit()
    return HardwareExecution(**spec, cmp=export)


@router.post("/{job_id}/executions", responses=problem_responses(403, 404, 409, 422))
def post_execution(
    job_id: RowId,
    body: HardwareLog,
    _principal: Writer,
    session: SessionDep,
    catalog: CatalogDep,
) -> HardwareLogResult:
    """One execution's log, stored as an iteration; idempotent per ``sequence``."""
    data = body.model_dump()
    claim = data.pop("claim")
    try:
        reply = service.record_execution(
            session, catalog.registry.load_robot, job_id=job_id, claim=claim, body=data
        )
    except (ClaimError, JobStateError) as exc:
        raise _refused(exc) from None
    session.commit()
    return HardwareLogResult(**reply)
