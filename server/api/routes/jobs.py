"""/jobs: launch learn and expand jobs, read their progress, cancel, resume, stream events.

Thin over ``server.services.jobs``, which admits a job (or refuses it) and writes its row;
the route commits it and hands it to the runner.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Callable
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response
from fastapi.sse import EventSourceResponse, ServerSentEvent
from sqlalchemy.orm import Session

from db.models import JobIterationRecord, JobRecord, JobStatus
from db.repository import job_recovery
from db.repository import jobs as repo
from db.repository.hardware import HARDWARE
from server.api.auth import WRITE_ACCESS, bearer, get_principal
from server.api.deps import (
    CatalogDep,
    DatabaseDep,
    ReadSessionDep,
    SessionDep,
    get_read_session,
)
from server.api.events import EVENTS_RESPONSE, job_events
from server.api.schemas.common import RowId, RowOffset, problem_responses
from server.api.schemas.jobs import (
    ExpandJobCreate,
    HardwareJobCreate,
    JobAccepted,
    JobCreate,
    JobIterationMetrics,
    JobIterationPublic,
    JobIterationsPublic,
    JobPublic,
    JobsPublic,
    JobStatusName,
    LearnJobCreate,
    QueryResultPublic,
)
from server.jobs.errors import JobRunnerUnavailableError
from server.jobs.runners import JobRunner
from server.services import hardware
from server.services import jobs as service

router = APIRouter(prefix="/jobs", tags=["jobs"])
log = logging.getLogger(__name__)
MAX_PAGE = 200
#: Key in a job's params of its procrastinate job id (team mode).
PROCRASTINATE_ID = "procrastinate_id"
#: The 202s name the job in Location (documented: schemathesis checks that it is sent).
_ACCEPTED: dict[int | str, dict[str, Any]] = {
    202: {
        "headers": {"Location": {"description": "/api/v1/jobs/{id}", "schema": {"type": "string"}}}
    }
}


def _public(record: JobRecord, e_p: list[float]) -> JobPublic:
    return JobPublic(
        id=record.id,
        type=record.type,
        status=record.status,  # type: ignore[arg-type]
        iterations_done=len(e_p),
        e_p=e_p,
        result_cmp_ids=list(record.result_cmp_ids),
        query_results=[QueryResultPublic(**result) for result in record.query_results],
        failure_reason=record.failure_reason,
        params=dict(record.params),
        created_at=record.created_at,
        started_at=record.started_at,
        finished_at=record.finished_at,
    )


@router.post(
    "",
    status_code=202,
    dependencies=WRITE_ACCESS,
    responses={**_ACCEPTED, **problem_responses(404, 409, 422, 503)},
)
def create_job(
    body: JobCreate,
    request: Request,
    session: SessionDep,
    database: DatabaseDep,
    catalog: CatalogDep,
    response: Response,
) -> JobAccepted:
    """Queue a learning job (``Location``: the job); its iterations stream at
    GET /jobs/{id}/events."""
    params = body.model_dump(exclude_none=True, by_alias=True)
    load_robot = catalog.registry.load_robot
    if isinstance(body, HardwareJobCreate):  # no runner: it waits for a robot client
        record = hardware.create_hardware_job(
            session, load_robot, cmp_id=body.cmp_id, init=body.init, mode=body.mode, params=params
        )
        session.commit()
        return _accepted(response, record.id, "waiting")
    if isinstance(body, ExpandJobCreate):
        record = service.create_expand_job(
            session, load_robot, robot=body.robot, queries=body.queries, params=params
        )
    else:
        record = service.create_cmp_job(
            session,
            database,
            load_robot,
            kind=body.type,
            cmp_id=body.cmp_id,
            init=body.init if isinstance(body, LearnJobCreate) else "zero",
            params=params,
        )
    session.commit()  # the runner reads it from another connection
    job_id = record.id
    # A job no runner took is deleted, not kept: the client gets a 503 and never learns its
    # id, so any row left (queued or failed) would be a job nobody asked for, shown in
    # every listing and count. Nothing else refers to a job that never ran.
    _submit(request, session, record, lambda s: job_recovery.withdraw_queued_job(s, job_id=job_id))
    return _accepted(response, job_id, "queued")


def _accepted(response: Response, job_id: int, status: JobStatusName) -> JobAccepted:
    """A 202's body; ``Location`` names the job, where its status can be polled."""
    response.headers["Location"] = f"/api/v1/jobs/{job_id}"
    return JobAccepted(id=job_id, status=status)


def _submit(
    request: Request, session: Session, record: JobRecord, undo: Callable[[Session], bool]
) -> None:
    """Hand the job to the runner; keep procrastinate's job id, which cancel aborts.

    The job is committed first (the runner reads it from another connection). If the runner
    does not take it, ``undo`` takes the commit back and the answer is a 503: a job is never
    left queued with no runner to run it, behind a 5xx (issue 28)."""
    runner: JobRunner = request.app.state.runner
    try:
        handle = runner.submit(record.id)
    except Exception as exc:
        log.error("job %s: the job runner did not take it: %r", record.id, exc)
        undone = undo(session)
        session.commit()
        kept = "" if undone else " (it had left the queue meanwhile, and was kept)"
        raise JobRunnerUnavailableError(
            f"the job runner cannot take jobs now ({exc}){kept}; try again later"
        ) from exc
    if isinstance(handle, int):  # only the distributed runner returns a queue id
        # A worker may hold the job already: this UPDATE writes params (and updated_at)
        # only, never the status columns the worker owns.
        record.params = {**record.params, PROCRASTINATE_ID: handle}
        session.commit()


@router.get("")
def list_jobs(
    session: ReadSessionDep,
    status: JobStatusName | None = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: RowOffset = 0,
) -> JobsPublic:
    records, count = repo.list_jobs(
        session, status=None if status is None else JobStatus(status), limit=limit, offset=offset
    )
    e_p = repo.e_p_series_of(session, job_ids=[r.id for r in records])
    data = [_public(r, e_p[r.id]) for r in records]
    return JobsPublic(data=data, count=count)


@router.get("/{job_id}", responses=problem_responses(404))
def read_job(job_id: RowId, session: ReadSessionDep) -> JobPublic:
    record = repo.get_job(session, job_id=job_id)
    return _public(record, repo.e_p_series(session, job_id=job_id))


@router.get("/{job_id}/iterations", responses=problem_responses(404))
def list_iterations(
    job_id: RowId,
    session: ReadSessionDep,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: RowOffset = 0,
    include: Annotated[
        list[Literal["trajectory"]] | None,
        Query(description="trajectory: each execution's path and curves (large; else null)"),
    ] = None,
) -> JobIterationsPublic:
    """One page of the job's executions in order; ``count`` covers all pages."""
    repo.get_job(session, job_id=job_id)  # 404 for unknown jobs
    with_trajectory = "trajectory" in (include or ())
    rows = repo.list_iterations(
        session, job_id=job_id, limit=limit, offset=offset, with_trajectory=with_trajectory
    )
    data = [_iteration_public(r, with_trajectory=with_trajectory) for r in rows]
    return JobIterationsPublic(data=data, count=repo.count_iterations(session, job_id=job_id))


def _iteration_public(record: JobIterationRecord, *, with_trajectory: bool) -> JobIterationPublic:
    if with_trajectory:
        return JobIterationPublic.model_validate(record)
    # Its trajectory was not read (and raises if touched): every other column, then null.
    metrics = JobIterationMetrics.model_validate(record)
    return JobIterationPublic(**dict(metrics), tp_w=record.tp_w, trajectory=None)


@router.post(
    "/{job_id}/cancel",
    status_code=202,
    dependencies=WRITE_ACCESS,
    responses={**_ACCEPTED, **problem_responses(404, 409)},
)
def cancel_job(
    job_id: RowId, request: Request, session: SessionDep, response: Response
) -> JobAccepted:
    """Queued jobs are cancelled at once, running ones within one iteration."""
    try:
        record = repo.request_cancel(session, job_id=job_id)
    except repo.JobStateError as exc:
        raise HTTPException(409, str(exc)) from None
    session.commit()
    runner: JobRunner = request.app.state.runner
    queue_id = record.params.get(PROCRASTINATE_ID)
    if queue_id is not None:
        # The runner's queue holds the job (team mode: procrastinate's abort, a still-queued
        # task is dropped); the flag above already stops the job on every runner.
        runner.abort(int(queue_id))
    return _accepted(response, record.id, record.status)  # type: ignore[arg-type]


@router.post(
    "/{job_id}/resume",
    status_code=202,
    dependencies=WRITE_ACCESS,
    responses={**_ACCEPTED, **problem_responses(404, 409, 503)},
)
def resume_job(
    job_id: RowId, request: Request, session: SessionDep, response: Response
) -> JobAccepted:
    """Continue an interrupted job from its last persisted TP."""
    job = repo.get_job(session, job_id=job_id)
    if job.type == HARDWARE:  # back to waiting, for a robot client to claim again
        try:
            hardware.resume(session, job_id=job_id)
        except repo.JobStateError as exc:
            raise HTTPException(409, str(exc)) from None
        session.commit()
        return _accepted(response, job_id, "waiting")
    reason = job.failure_reason  # kept if the runner fails
    try:
        record = repo.requeue(session, job_id=job_id)
    except repo.JobStateError as exc:
        raise HTTPException(409, str(exc)) from None
    session.commit()

    def undo(session: Session) -> bool:  # back to interrupted, resumable as it was
        return job_recovery.undo_resume(session, job_id=job_id, reason=reason or "interrupted")

    _submit(request, session, record, undo)
    return _accepted(response, record.id, "queued")


def _existing_job(
    job_id: RowId, session: Annotated[Session, Depends(get_read_session, scope="function")]
) -> int:
    """``job_id`` if the job exists: a dependency, so that an unknown job is a 404 before
    the stream starts (a generator's body only runs once the 200 is sent). Its session
    closes before the stream starts: a stream, kept open by the pings, would hold its
    connection and transaction for as long as it lasts."""
    repo.get_job(session, job_id=job_id)
    return job_id


@router.get(
    "/{job_id}/events",
    response_class=EventSourceResponse,
    responses={200: EVENTS_RESPONSE, **problem_responses(404)},
)
async def stream_events(
    job_id: Annotated[int, Depends(_existing_job)], request: Request
) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: ``iteration`` per execution, ``status`` per status change, and
    a ``: ping`` comment after 15 s without either.

    Event ids are ``<iterations sent>.<statuses sent>``; reconnect with ``Last-Event-ID``
    to resume. A finished job's stream replays its history and ends.
    """
    last = request.headers.get("last-event-id")

    async def still_allowed() -> bool:
        # The key that opened the stream, asked again (a dict lookup for 10 s, and at once
        # refused on this server after its revocation): a stream is not a pass for life.
        try:
            await get_principal(request, await bearer(request))
        except HTTPException:
            return False
        return True

    async for event in job_events(
        request.app.state.db,
        job_id,
        last_event_id=last,
        request=request,
        still_allowed=still_allowed,
    ):
        yield event
