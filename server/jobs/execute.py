"""The job function: run one learn, evaluate or expand job against the database, start to
finish, as one run that holds the job (``server.jobs.claim``)."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any

from sqlalchemy.exc import DBAPIError
from sqlalchemy.orm import Session

from db.engine import Database
from db.errors import JobSupersededError, RecordNotFoundError
from db.models import JobStatus
from db.repository.jobs import finish_job, get_job
from db.transient import describe_fault, is_transient
from server import logs
from server.jobs.claim import JobRun
from server.jobs.expand_job import expand_job
from server.jobs.learn_job import Outcome, evaluate_job, job_learning_params, learn_job
from server.jobs.progress import JobCancelledError, Progress
from server.learning.errors import CmpError

__all__ = ["job_learning_params", "run_job"]

log = logging.getLogger(__name__)
#: What ``run_job`` returns when the job was not its to run, or stopped being its.
NOT_CLAIMED = "not claimed"
SUPERSEDED = "superseded"


def run_job(
    database: Database | str,
    job_id: int,
    *,
    worker: str | None = None,
    should_abort: Callable[[], bool] | None = None,
) -> str:
    """Claim job ``job_id`` and run it; returns its final status, NOT_CLAIMED (another run
    has it) or SUPERSEDED (taken over while this run was paused: it wrote nothing after)."""
    db = Database.connect(database) if isinstance(database, str) else database
    worker = worker or f"embedded:{os.getpid()}"
    token = logs.job_id.set(str(job_id))  # every line logged while it runs names the job
    try:
        run = JobRun.start(db, job_id, worker)
        if run is None:
            log.info("job %s: not claimed (another worker has it)", job_id)
            return NOT_CLAIMED
        try:
            status, reason, ids = _outcome(run, worker, should_abort or (lambda: False))
            run.write(
                lambda session: finish_job(
                    session, job_id=job_id, status=status, reason=reason, result_cmp_ids=ids
                )
            )
        except JobSupersededError as exc:
            # Never a status of its own: the run that holds the job now reports it.
            log.warning("job %s: superseded; this run stops, writing nothing: %s", job_id, exc)
            return SUPERSEDED
        log.info("job %s: %s%s", job_id, status.value, f" ({reason})" if reason else "")
        return status.value
    finally:
        logs.job_id.reset(token)
        if isinstance(database, str):
            db.close()


def _outcome(run: JobRun, worker: str, should_abort: Callable[[], bool]) -> Outcome:
    """The job's function, run; how it ended, its errors included. JobSupersededError
    passes through: a run that lost its job has no say in how the job ends."""
    try:
        progress = Progress.resume(run, should_abort)
        kind, params = run.read(lambda session: _kind_and_params(session, run.job_id))
        log.info("job %s: %s started on %s", run.job_id, kind, worker)
        if kind == "learn":
            return learn_job(run, params, progress)
        if kind == "evaluate":
            return evaluate_job(run, params, progress)
        return expand_job(run, params, progress)
    except JobSupersededError:
        raise
    except JobCancelledError:
        return JobStatus.CANCELLED, "cancelled", None
    except CmpError as exc:  # bad input discovered at run time: a clear failure
        return JobStatus.FAILED, str(exc), None
    except RecordNotFoundError as exc:  # its CMP was deleted before or while it ran
        return JobStatus.FAILED, f"{exc} (deleted while the job ran)", None
    except DBAPIError as exc:
        if not is_transient(exc):
            log.exception("job %s crashed", run.job_id)
            return JobStatus.FAILED, f"internal error: {exc!r}", None
        # The database, not the job: what is persisted stays, and resume goes on from it.
        reason = f"a database fault outlasted its retries ({describe_fault(exc)}); "
        log.warning("job %s: interrupted: %s", run.job_id, reason)
        return JobStatus.INTERRUPTED, reason + "POST .../resume continues it", None
    except Exception as exc:  # never leave a job "running" behind
        log.exception("job %s crashed", run.job_id)
        return JobStatus.FAILED, f"internal error: {exc!r}", None


def _kind_and_params(session: Session, job_id: int) -> tuple[str, dict[str, Any]]:
    job = get_job(session, job_id=job_id)
    return job.type, dict(job.params)
