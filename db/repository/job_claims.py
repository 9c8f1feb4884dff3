"""The fence of a job's run: each transaction a run makes first proves it still holds the job.

A run holds its job while the job is ``running`` under the run's claim (``jobs.claim_job``
hands one out per run). A run paused past a takeover (a stopped VM, a SIGSTOP) wakes to
find the job queued, or running under another claim: its next transaction fails here,
before it writes anything, and the run stops (``JobSupersededError``).
"""

from __future__ import annotations

from typing import Any, cast

from sqlalchemy import CursorResult, select, update
from sqlalchemy.orm import Session

from db.base import utcnow
from db.errors import JobSupersededError
from db.models import JobRecord, JobStatus


def _held_by(job_id: int, claim: str) -> tuple[Any, ...]:
    return (
        JobRecord.id == job_id,
        JobRecord.status == JobStatus.RUNNING.value,
        JobRecord.claim == claim,
    )


def hold_claim(session: Session, *, job_id: int, claim: str) -> None:
    """The first statement of every write transaction of a run: raises JobSupersededError
    unless job ``job_id`` is running under ``claim``.

    It is an UPDATE, so that on PostgreSQL the job's row stays locked until the transaction
    ends: a takeover, a cancel or another claim (all of which lock the row) waits for this
    transaction instead of slipping in between the check and the writes. SQLite's write
    transactions (BEGIN IMMEDIATE) are serialized anyway.
    """
    result = session.execute(
        update(JobRecord)
        .where(*_held_by(job_id, claim))
        .values(updated_at=utcnow())
        .execution_options(synchronize_session=False)
    )
    if cast(CursorResult[Any], result).rowcount != 1:
        raise JobSupersededError(job_id, _status(session, job_id))


def cancel_requested_of_run(session: Session, *, job_id: int, claim: str) -> bool:
    """Whether the job's cancel flag is set; JobSupersededError if the run lost it (a read:
    the check between two executions, which also stops a run that persists nothing)."""
    flag = session.scalar(select(JobRecord.cancel_requested).where(*_held_by(job_id, claim)))
    if flag is None:
        raise JobSupersededError(job_id, _status(session, job_id))
    return bool(flag)


def _status(session: Session, job_id: int) -> str | None:
    return session.scalar(select(JobRecord.status).where(JobRecord.id == job_id))
