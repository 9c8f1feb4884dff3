"""Jobs and their iterations: create, claim (one runner per job), progress, cancel, finish.

Every status change goes through ``job_states.set_status`` (the transitions of
``db.vocabulary.JOB_TRANSITIONS``); a run's own writes are fenced by ``job_claims``.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Mapping, Sequence
from typing import Any, cast

from sqlalchemy import CursorResult, func, select, update
from sqlalchemy.orm import Session, defer

from db.base import utcnow
from db.errors import RecordNotFoundError
from db.iteration import IterationMetrics, IterationTrajectory
from db.models import JobIterationRecord, JobRecord, JobStatus
from db.repository.job_states import JobStateError, JobTransitionError, locked_job, set_status
from db.vocabulary import TERMINAL_JOB_STATUSES
from server.learning.errors import InvalidInputError

__all__ = ["JobStateError", "JobTransitionError"]  # where callers have always found them


def create_job(session: Session, *, type: str, params: Mapping[str, Any]) -> JobRecord:
    record = JobRecord(
        type=type,
        status=JobStatus.QUEUED.value,
        params=dict(params),
        result_cmp_ids=[],
        status_history=[JobStatus.QUEUED.value],
    )
    session.add(record)
    session.flush()
    return record


def get_job(session: Session, *, job_id: int) -> JobRecord:
    record = session.get(JobRecord, job_id)
    if record is None:
        raise RecordNotFoundError("job", job_id)
    return record


def list_jobs(
    session: Session, *, status: JobStatus | None = None, limit: int = 50, offset: int = 0
) -> tuple[list[JobRecord], int]:
    conditions = [] if status is None else [JobRecord.status == status.value]
    rows = session.scalars(
        select(JobRecord)
        .where(*conditions)
        .order_by(JobRecord.id.desc())
        .limit(limit)
        .offset(offset)
    ).all()
    count = session.scalar(select(func.count()).select_from(JobRecord).where(*conditions)) or 0
    return list(rows), int(count)


def claim_job(session: Session, *, job_id: int, worker: str) -> str | None:
    """Atomically move a queued job to running for ``worker``; the new run's claim token
    (every write of the run checks it: ``job_claims.hold_claim``), or None if another
    worker took the job first."""
    claim = uuid.uuid4().hex
    # queued -> running (in JOB_TRANSITIONS) as one conditional UPDATE: two claims of one
    # job cannot both match, whatever the isolation of their transactions
    result = session.execute(
        update(JobRecord)
        .where(JobRecord.id == job_id, JobRecord.status == JobStatus.QUEUED.value)
        .values(status=JobStatus.RUNNING.value, worker=worker, started_at=utcnow(), claim=claim)
        .execution_options(synchronize_session=False)
    )
    if cast(CursorResult[Any], result).rowcount != 1:
        return None
    record = get_job(session, job_id=job_id)
    session.refresh(record)
    record.status_history = [*record.status_history, JobStatus.RUNNING.value]
    session.flush()
    return claim


def add_iteration(
    session: Session,
    *,
    job_id: int,
    iteration: int,
    query_index: int,
    query_iteration: int,
    metrics: IterationMetrics | Mapping[str, float],
    tp_w: Sequence[Sequence[float]] | None,
    trajectory: IterationTrajectory | Mapping[str, Any] | None,
) -> JobIterationRecord:
    """Insert one iteration row. Raises InvalidInputError naming a non-finite value.

    ``trajectory`` is stored as given when it is a mapping (``IterationTrajectory.to_dict``
    is what runners write); an ``IterationTrajectory`` is converted here."""
    if not isinstance(metrics, IterationMetrics):
        metrics = IterationMetrics.from_dict(metrics)
    if tp_w is not None and not all(math.isfinite(float(v)) for row in tp_w for v in row):
        raise InvalidInputError("tp_w", "contains NaN or Inf")
    if isinstance(trajectory, IterationTrajectory):
        trajectory = trajectory.to_dict()
    record = JobIterationRecord(
        job_id=job_id,
        iteration=iteration,
        query_index=query_index,
        query_iteration=query_iteration,
        **metrics.to_dict(),
        tp_w=[list(row) for row in tp_w] if tp_w is not None else None,
        trajectory=dict(trajectory) if trajectory is not None else None,
    )
    session.add(record)
    session.flush()
    return record


def list_iterations(
    session: Session,
    *,
    job_id: int,
    after: int = -1,
    limit: int | None = None,
    offset: int = 0,
    with_trajectory: bool = True,
) -> list[JobIterationRecord]:
    """Rows in order; without ``with_trajectory`` their (large) trajectory is not read and
    must not be touched (it would load row by row)."""
    statement = (
        select(JobIterationRecord)
        .where(JobIterationRecord.job_id == job_id, JobIterationRecord.iteration > after)
        .order_by(JobIterationRecord.iteration)
        .offset(offset)
    )
    if not with_trajectory:
        statement = statement.options(defer(JobIterationRecord.trajectory, raiseload=True))
    if limit is not None:
        statement = statement.limit(limit)
    return list(session.scalars(statement).all())


def count_iterations(session: Session, *, job_id: int) -> int:
    statement = select(func.count()).where(JobIterationRecord.job_id == job_id)
    return int(session.scalar(statement) or 0)


def query_iteration_counts(session: Session, *, job_id: int) -> dict[int, int]:
    """Rows of ``job_id`` per query index (only queries with rows)."""
    statement = (
        select(JobIterationRecord.query_index, func.count())
        .where(JobIterationRecord.job_id == job_id)
        .group_by(JobIterationRecord.query_index)
    )
    return {int(index): int(count) for index, count in session.execute(statement)}


def iteration_counts(session: Session, *, job_ids: Sequence[int]) -> dict[int, int]:
    """Rows of each job, in one grouped query (a poll of many jobs: not one per job)."""
    counts = dict.fromkeys(job_ids, 0)
    if not counts:
        return counts
    statement = (
        select(JobIterationRecord.job_id, func.count())
        .where(JobIterationRecord.job_id.in_(counts))
        .group_by(JobIterationRecord.job_id)
    )
    for job_id, count in session.execute(statement):
        counts[int(job_id)] = int(count)
    return counts


def job_status_counts(session: Session) -> dict[str, int]:
    """How many jobs are in each status (statuses with none are left out)."""
    statement = select(JobRecord.status, func.count()).group_by(JobRecord.status)
    return {str(status): int(count) for status, count in session.execute(statement)}


def count_all_iterations(session: Session) -> int:
    """Iteration rows of every job: the executions ever persisted."""
    return int(session.scalar(select(func.count()).select_from(JobIterationRecord)) or 0)


def e_p_series(session: Session, *, job_id: int) -> list[float]:
    statement = (
        select(JobIterationRecord.e_p)
        .where(JobIterationRecord.job_id == job_id)
        .order_by(JobIterationRecord.iteration)
    )
    return [float(v) for v in session.scalars(statement).all()]


def learned_series(session: Session, *, job_id: int) -> list[bool]:
    """Whether eq. 10-11 ran during each execution of the job, in order (``e_p_series``'s)."""
    statement = (
        select(JobIterationRecord.trajectory)
        .where(JobIterationRecord.job_id == job_id)
        .order_by(JobIterationRecord.iteration)
    )
    return [bool((t or {}).get("learned", True)) for t in session.scalars(statement).all()]


def e_p_series_of(session: Session, *, job_ids: Sequence[int]) -> dict[int, list[float]]:
    """``e_p_series`` of each job, in one query (a page of jobs: not one query per job)."""
    series: dict[int, list[float]] = {job_id: [] for job_id in job_ids}
    if not series:
        return series
    statement = (
        select(JobIterationRecord.job_id, JobIterationRecord.e_p)
        .where(JobIterationRecord.job_id.in_(series))
        .order_by(JobIterationRecord.job_id, JobIterationRecord.iteration)
    )
    for job_id, e_p in session.execute(statement):
        series[job_id].append(float(e_p))
    return series


def request_cancel(session: Session, *, job_id: int) -> JobRecord:
    """Queued or interrupted jobs are cancelled at once; running ones at their next iteration."""
    record = locked_job(session, job_id=job_id)
    status = JobStatus(record.status)
    if status in TERMINAL_JOB_STATUSES:
        raise JobStateError(job_id, record.status, "it can no longer be cancelled")
    record.cancel_requested = True
    if status in (JobStatus.QUEUED, JobStatus.WAITING, JobStatus.INTERRUPTED):
        finish_job(session, job_id=job_id, status=JobStatus.CANCELLED, reason="cancelled")
    session.flush()
    return record


def finish_job(
    session: Session,
    *,
    job_id: int,
    status: JobStatus,
    reason: str | None = None,
    result_cmp_ids: Sequence[int] | None = None,
) -> JobRecord:
    """A new status (JobTransitionError if JOB_TRANSITIONS lacks it), its reason and, for a
    finished job, ``finished_at``. A run finishes its job inside ``JobRun.write``."""
    record = locked_job(session, job_id=job_id)
    set_status(record, status)
    record.failure_reason = reason
    record.finished_at = utcnow() if status in TERMINAL_JOB_STATUSES else None
    if result_cmp_ids is not None:
        record.result_cmp_ids = list(result_cmp_ids)
    session.flush()
    return record


def add_query_result(session: Session, *, job_id: int, result: dict[str, Any]) -> None:
    """Record one finished query of an expand job (with its CMP, in the same transaction)."""
    record = get_job(session, job_id=job_id)
    record.query_results = [*record.query_results, result]
    if result.get("cmp_id") is not None:
        record.result_cmp_ids = [*record.result_cmp_ids, int(result["cmp_id"])]
    session.flush()


def interrupt_running(session: Session, *, worker_prefix: str = "embedded:") -> list[int]:
    """Jobs left running by a dead embedded runner become interrupted (at service start)."""
    rows = session.scalars(
        select(JobRecord)
        .where(
            JobRecord.status == JobStatus.RUNNING.value, JobRecord.worker.startswith(worker_prefix)
        )
        .with_for_update()  # none may finish meanwhile: its transition would be refused
    ).all()
    for record in rows:
        finish_job(
            session,
            job_id=record.id,
            status=JobStatus.INTERRUPTED,
            reason="the service stopped while the job ran; POST .../resume continues it",
        )
    return [record.id for record in rows]


def take_over(session: Session, *, job_id: int, worker: str) -> bool:
    """A job running on ``worker``, which stopped heartbeating, back to queued with
    ``resume``: the next worker to claim it goes on from its persisted iterations. False if
    the job is no longer running there (finished, or already taken over)."""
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
    set_status(record, JobStatus.QUEUED)
    record.params = {**record.params, "resume": True}
    record.worker = None
    session.flush()
    return True


def requeue(session: Session, *, job_id: int) -> JobRecord:
    """An interrupted job back to queued (resume), keeping its iterations."""
    record = locked_job(session, job_id=job_id)
    if record.status != JobStatus.INTERRUPTED.value:
        raise JobStateError(job_id, record.status, "only interrupted jobs can be resumed")
    set_status(record, JobStatus.QUEUED)
    record.failure_reason = None
    record.cancel_requested = False
    record.params = {**record.params, "resume": True}
    session.flush()
    return record


def queued_job_ids(session: Session) -> list[int]:
    statement = select(JobRecord.id).where(JobRecord.status == JobStatus.QUEUED.value)
    return [int(v) for v in session.scalars(statement.order_by(JobRecord.id)).all()]


def unfinished_jobs_of_cmp(session: Session, *, cmp_id: int) -> list[int]:
    """Ids of the learn and evaluate jobs on ``cmp_id`` that may still run: queued, running
    or interrupted (resumable). Unfinished jobs are few, so params are read here rather than
    queried as JSON (which SQLite and PostgreSQL spell differently)."""
    statement = select(JobRecord.id, JobRecord.params).where(
        JobRecord.type.in_(("learn", "evaluate", "hardware")),
        JobRecord.status.notin_([status.value for status in TERMINAL_JOB_STATUSES]),
    )
    return [int(i) for i, params in session.execute(statement) if params.get("cmp_id") == cmp_id]
