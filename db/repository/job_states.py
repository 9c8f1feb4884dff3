"""A job's status changes: the one function that makes them, and the errors it raises.

Only the transitions of ``db.vocabulary.JOB_TRANSITIONS`` happen; any other is refused
with JobTransitionError, whoever asks (a stale run, a late cancel, a dead worker's cleanup).
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from db.errors import RecordNotFoundError
from db.models import JobRecord, JobStatus
from db.vocabulary import JOB_TRANSITIONS


class JobStateError(Exception):
    """The job is not in a state that allows the request (e.g. resuming a finished job)."""

    def __init__(self, job_id: int, status: str, wanted: str) -> None:
        super().__init__(f"job {job_id} is {status}; {wanted}")
        self.job_id = job_id
        self.status = status


class JobTransitionError(JobStateError):
    """A status change that JOB_TRANSITIONS lacks (e.g. a finished job changed again)."""

    def __init__(self, job_id: int, status: str, new: JobStatus) -> None:
        super().__init__(job_id, status, f"it cannot become {new.value}")
        self.new = new


def locked_job(session: Session, *, job_id: int) -> JobRecord:
    """The job as committed now, its row locked until the transaction ends (PostgreSQL; a
    SQLite write transaction holds the whole file): a status change reads what it changes."""
    record = session.get(JobRecord, job_id, with_for_update=True, populate_existing=True)
    if record is None:
        raise RecordNotFoundError("job", job_id)
    return record


def set_status(record: JobRecord, status: JobStatus) -> None:
    """Every status change goes through here: one that JOB_TRANSITIONS lacks is refused."""
    if status not in JOB_TRANSITIONS[JobStatus(record.status)]:
        raise JobTransitionError(record.id, record.status, status)
    record.status = status.value
    record.status_history = [*record.status_history, status.value]
