"""A job has one owner at a time (issue 28): a run's writes are refused once another run
claimed the job, and no status change outside JOB_TRANSITIONS happens, on both backends."""

from __future__ import annotations

import threading
import time

import pytest

from db.engine import Database
from db.errors import JobSupersededError
from db.models import JobRecord, JobStatus
from db.repository import jobs as repo
from db.repository.job_claims import cancel_requested_of_run, hold_claim
from db.repository.job_recovery import interrupt_job_of_dead_worker
from db.vocabulary import JOB_TRANSITIONS, TERMINAL_JOB_STATUSES
from server.jobs.claim import JobRun

METRICS = {
    "e_p": 0.1,
    "mean_error_m": 1e-3,
    "max_error_m": 2e-3,
    "final_error_m": 5e-4,
    "peak_torque_nm": 3.0,
}
#: How long the first transaction keeps the row while the takeover waits for it [s].
HOLD_S = 0.5


def _job(database: Database) -> int:
    with database.transaction() as session:
        return int(repo.create_job(session, type="learn", params={}).id)


def _add_iteration(session, job_id: int, iteration: int) -> None:
    repo.add_iteration(
        session,
        job_id=job_id,
        iteration=iteration,
        query_index=0,
        query_iteration=iteration,
        metrics=METRICS,
        tp_w=None,
        trajectory=None,
    )


def _row(database: Database, job_id: int) -> tuple[str, list[str], int, list]:
    with database.read() as session:
        job = repo.get_job(session, job_id=job_id)
        rows = repo.count_iterations(session, job_id=job_id)
        return job.status, list(job.status_history), rows, list(job.query_results)


def _finish(run: JobRun, status: JobStatus) -> None:
    run.write(lambda session: repo.finish_job(session, job_id=run.job_id, status=status))


def test_a_stale_runs_writes_are_refused_after_another_run_claimed_the_job(
    database: Database,
) -> None:
    job_id = _job(database)
    stale = JobRun.start(database, job_id, "worker-a")
    assert stale is not None
    stale.write(lambda session: _add_iteration(session, job_id, 0))
    with database.transaction() as session:  # worker-a went silent: the takeover
        assert repo.take_over(session, job_id=job_id, worker="worker-a")
    fresh = JobRun.start(database, job_id, "worker-b")
    assert fresh is not None and fresh.claim != stale.claim

    # Each kind of write the stale run makes: an iteration, a query result, the finish.
    refused = [
        lambda session: _add_iteration(session, job_id, 1),
        lambda session: repo.add_query_result(
            session, job_id=job_id, result={"index": 0, "cmp_id": None}
        ),
        lambda session: repo.finish_job(session, job_id=job_id, status=JobStatus.FAILED),
    ]
    for work in refused:
        with pytest.raises(JobSupersededError, match="no longer this run's"):
            stale.write(work)
    with pytest.raises(JobSupersededError):
        stale.cancel_requested()
    assert _row(database, job_id) == ("running", ["queued", "running", "queued", "running"], 1, [])

    fresh.write(lambda session: _add_iteration(session, job_id, 1))  # the owner writes on
    assert fresh.cancel_requested() is False
    _finish(fresh, JobStatus.SUCCEEDED)
    status, history, rows, _ = _row(database, job_id)
    assert (status, rows) == ("succeeded", 2)
    assert history == ["queued", "running", "queued", "running", "succeeded"]
    with pytest.raises(JobSupersededError):  # finished: no run holds it any more
        fresh.write(lambda session: _add_iteration(session, job_id, 2))


def test_a_claim_is_refused_on_a_job_that_is_not_queued(database: Database) -> None:
    job_id = _job(database)
    with database.transaction() as session:
        first = repo.claim_job(session, job_id=job_id, worker="a")
        second = repo.claim_job(session, job_id=job_id, worker="b")
    assert first is not None and len(first) == 32 and second is None
    with database.read() as session:
        assert repo.get_job(session, job_id=job_id).claim == first
        assert cancel_requested_of_run(session, job_id=job_id, claim=first) is False
        with pytest.raises(JobSupersededError):
            cancel_requested_of_run(session, job_id=job_id, claim="0" * 32)


def _force_status(database: Database, job_id: int, status: JobStatus) -> None:
    """The job put straight into ``status`` (a test's setup, bypassing the transitions)."""
    with database.transaction() as session:
        record = session.get(JobRecord, job_id)
        assert record is not None
        record.status, record.status_history = status.value, [status.value]


@pytest.mark.parametrize("start", list(JobStatus), ids=str)
def test_only_the_listed_transitions_happen(database: Database, start: JobStatus) -> None:
    job_id = _job(database)
    for target in JobStatus:
        _force_status(database, job_id, start)
        allowed = target in JOB_TRANSITIONS[start]
        try:
            with database.transaction() as session:
                repo.finish_job(session, job_id=job_id, status=target)
        except repo.JobTransitionError as exc:
            assert not allowed, exc
            assert _row(database, job_id)[:2] == (start.value, [start.value])  # unchanged
        else:
            assert allowed, f"{start} -> {target} went through"
            assert _row(database, job_id)[:2] == (target.value, [start.value, target.value])


def test_a_finished_job_never_changes_again(database: Database) -> None:
    assert all(JOB_TRANSITIONS[status] == frozenset() for status in TERMINAL_JOB_STATUSES)
    job_id = _job(database)
    _force_status(database, job_id, JobStatus.FAILED)
    refused = pytest.raises(repo.JobTransitionError, match="failed; it cannot become succeeded")
    with refused, database.transaction() as session:
        repo.finish_job(session, job_id=job_id, status=JobStatus.SUCCEEDED)
    with pytest.raises(repo.JobStateError), database.transaction() as session:
        repo.requeue(session, job_id=job_id)
    with pytest.raises(repo.JobStateError), database.transaction() as session:
        repo.request_cancel(session, job_id=job_id)
    with database.transaction() as session:  # a dead worker's cleanup leaves it alone
        assert not interrupt_job_of_dead_worker(session, job_id=job_id, worker="w", reason="x")
    assert _row(database, job_id)[:2] == ("failed", ["failed"])


def test_a_takeover_waits_for_the_runs_open_transaction(database: Database) -> None:
    """The check and the writes are one transaction: a takeover that comes between them
    waits until the run commits, then finds the job as the run left it."""
    job_id = _job(database)
    run = JobRun.start(database, job_id, "worker-a")
    assert run is not None
    took_over_at: list[float] = []

    def take_over() -> None:
        with database.transaction() as session:
            took_over_at.append(time.monotonic() if repo.take_over(
                session, job_id=job_id, worker="worker-a"
            ) else -1.0)  # fmt: skip

    with database.transaction() as session:
        hold_claim(session, job_id=job_id, claim=run.claim)
        thief = threading.Thread(target=take_over)
        thief.start()
        time.sleep(HOLD_S)
        _add_iteration(session, job_id, 0)
        committed_at = time.monotonic()
    thief.join(timeout=30)
    assert len(took_over_at) == 1 and took_over_at[0] >= committed_at  # it waited
    assert _row(database, job_id)[:3] == ("queued", ["queued", "running", "queued"], 1)
