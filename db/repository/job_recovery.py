"""Jobs whose runner failed them: a worker process that died, a runner that refused a job.

Apart from ``jobs`` (claim, progress, finish), so that these undo steps stay in one place:
each changes a job only in the state its caller saw, so a job that went on meanwhile (a
worker claimed it, another run finished it) is never touched.
"""

from __future__ import annotations

from typing import Any, cast

from sqlalchemy import CursorResult, delete, select
from sqlalchemy.orm import Session

from db.models import JobRecord, JobStatus
from db.repository.jobs import finish_job


def interrupt_job_of_dead_worker(
    session: Session, *, job_id: int, worker: str, reason: str
) -> bool:
    """Job ``job_id``, still ``running`` on ``worker`` (its process is dead), becomes
    ``interrupted`` with ``reason``; False if it is not running there (never claimed,
    finished, or taken by another worker)."""
    record = session.scalar(
        select(JobRecord)
        .where(
            JobRecord.id == job_id,
            JobRecord.status == JobStatus.RUNNING.value,
            JobRecord.worker == worker,
        )
        .with_for_update()
    )
    if record is None:
        return False
    finish_job(session, job_id=job_id, status=JobStatus.INTERRUPTED, reason=reason)
    return True


def job_status(session: Session, *, job_id: int) -> str | None:
    """The job's status, or None when there is no such job (deleted)."""
    return session.scalar(select(JobRecord.status).where(JobRecord.id == job_id))


def withdraw_queued_job(session: Session, *, job_id: int) -> bool:
    """Delete job ``job_id`` if it is still ``queued``: a new job that no runner took. The
    client was answered an error and never learnt its id, so a row left behind would be a
    job nobody asked to run. False if it is no longer queued (a runner took it after all)."""
    result = session.execute(
        delete(JobRecord)
        .where(JobRecord.id == job_id, JobRecord.status == JobStatus.QUEUED.value)
        .execution_options(synchronize_session=False)
    )
    return cast(CursorResult[Any], result).rowcount == 1


def undo_resume(session: Session, *, job_id: int, reason: str) -> bool:
    """A resumed job that no runner took, from ``queued`` back to ``interrupted`` (where
    ``resume`` can be asked again); False if it is no longer queued."""
    record = session.scalar(
        select(JobRecord)
        .where(JobRecord.id == job_id, JobRecord.status == JobStatus.QUEUED.value)
        .with_for_update()
    )
    if record is None:
        return False
    finish_job(session, job_id=job_id, status=JobStatus.INTERRUPTED, reason=reason)
    return True
