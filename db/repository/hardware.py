"""Hardware jobs' rows: create one waiting, claim it for a robot client, hold its robot side
(``hardware_sessions``), and find the ones whose robot went silent."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any, cast

from sqlalchemy import CursorResult, select, update
from sqlalchemy.orm import Session

from db.base import utcnow
from db.hardware_models import HardwareSessionRecord
from db.models import JobRecord, JobStatus
from db.repository.job_states import set_status
from db.repository.jobs import JobStateError, get_job

#: The ``jobs.type`` of a hardware job.
HARDWARE = "hardware"
#: ``jobs.worker`` of a claimed hardware job: this prefix and the client's identity.
WORKER_PREFIX = "robot:"


def create_hardware_job(
    session: Session, *, params: Mapping[str, Any], mode: str, w: Sequence[Sequence[float]]
) -> JobRecord:
    """A waiting hardware job, whose first execution will start from the weights ``w``."""
    record = JobRecord(
        type=HARDWARE,
        status=JobStatus.WAITING.value,
        params=dict(params),
        result_cmp_ids=[],
        status_history=[JobStatus.WAITING.value],
    )
    session.add(record)
    session.flush()
    session.add(
        HardwareSessionRecord(
            job_id=record.id,
            mode=mode,
            next_sequence=0,
            learn_next=True,
            w=[list(map(float, row)) for row in w],
        )
    )
    session.flush()
    return record


def get_session(session: Session, *, job_id: int) -> HardwareSessionRecord:
    """The robot side of hardware job ``job_id``: RecordNotFoundError (404) for an unknown
    job, JobStateError (409) for a job of another type, which no robot client runs."""
    record = session.get(HardwareSessionRecord, job_id)
    if record is None:
        job = get_job(session, job_id=job_id)
        raise JobStateError(
            job_id, job.status, f"it is a {job.type} job: only hardware jobs have a robot client"
        )
    return record


def claim(
    session: Session, *, job_id: int, client: str, claim_sha256: str, now: datetime | None = None
) -> HardwareSessionRecord:
    """Atomically move a waiting hardware job to running for ``client``; JobStateError when
    it is not waiting (another client took it, or it finished)."""
    robot_side = get_session(session, job_id=job_id)
    now = now or utcnow()
    result = session.execute(
        update(JobRecord)
        .where(JobRecord.id == job_id, JobRecord.status == JobStatus.WAITING.value)
        .values(status=JobStatus.RUNNING.value, worker=f"{WORKER_PREFIX}{client}"[:200])
        .execution_options(synchronize_session=False)
    )
    if cast(CursorResult[Any], result).rowcount != 1:
        job = get_job(session, job_id=job_id)
        session.refresh(job)
        raise JobStateError(job_id, job.status, "only a waiting hardware job can be claimed")
    job = get_job(session, job_id=job_id)
    session.refresh(job)
    job.status_history = [*job.status_history, JobStatus.RUNNING.value]
    if job.started_at is None:
        job.started_at = now
    robot_side.claim_sha256 = claim_sha256
    robot_side.client = client
    robot_side.claimed_at = now
    robot_side.last_seen_at = now
    session.flush()
    return robot_side


def reopen(session: Session, *, job_id: int, check_first: bool) -> JobRecord:
    """An interrupted hardware job back to waiting (resume), for any client to claim; its
    iterations stay. ``check_first``: its next execution runs the TP with the weights fixed."""
    job = get_job(session, job_id=job_id)
    if job.status != JobStatus.INTERRUPTED.value:
        raise JobStateError(job_id, job.status, "only interrupted jobs can be resumed")
    robot_side = get_session(session, job_id=job_id)
    set_status(job, JobStatus.WAITING)
    job.failure_reason = None
    job.cancel_requested = False
    job.worker = None
    robot_side.claim_sha256 = None
    robot_side.learn_next = robot_side.learn_next and not check_first
    session.flush()
    return job


def silent_jobs(session: Session, *, seen_before: datetime) -> list[int]:
    """Running hardware jobs whose client has not been heard from since ``seen_before``.

    PostgreSQL: the robot-side rows are locked (FOR UPDATE), so a row that a request of its
    client is writing is read once that request has committed, with the time of its reply,
    not the time it had before (SQLite's BEGIN IMMEDIATE serialises the two already)."""
    statement = (
        select(JobRecord.id)
        .join(HardwareSessionRecord, HardwareSessionRecord.job_id == JobRecord.id)
        .where(
            JobRecord.type == HARDWARE,
            JobRecord.status == JobStatus.RUNNING.value,
            HardwareSessionRecord.last_seen_at < seen_before,
        )
        .order_by(JobRecord.id)
        .with_for_update(of=HardwareSessionRecord)
    )
    return [int(v) for v in session.scalars(statement).all()]
