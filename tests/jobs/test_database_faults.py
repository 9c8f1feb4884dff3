"""A database fault while a job runs (issue 28, item 3): a transient one is retried and the
job succeeds; one that outlasts the retries leaves the job ``interrupted``, and resume
completes it. Never ``failed``.

The fault is real where it can be: on PostgreSQL the run's own connection is terminated
(``pg_terminate_backend``, what a restart or a failover does to it); on SQLite the driver
reports a locked file, as it does when another writer outlasts the busy timeout.
"""

from __future__ import annotations

import logging
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import psycopg
import pytest
from sqlalchemy import event

from db import transient
from db.engine import Database
from db.repository.jobs import create_job, get_job, list_iterations, requeue
from server.jobs.execute import run_job

#: One 0.5 s reach (dx, dy, duration_s, payload_kg): a job of a few executions.
QUERIES = [[0.1, 0.0, 0.5, 0.0]]


class _IterationFaults:
    """Makes INSERTs of iteration rows fail: ``budget`` of them, after the first ``spare``."""

    def __init__(self, database: Database, *, spare: int, budget: int) -> None:
        self.database, self.spare, self.budget = database, spare, budget
        self.inserts = self.faults = 0

    def __call__(self, conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
        if not statement.lstrip().upper().startswith("INSERT INTO JOB_ITERATIONS"):
            return
        self.inserts += 1
        if self.inserts <= self.spare or self.faults >= self.budget:
            return
        self.faults += 1
        if self.database.backend == "postgresql":
            self._terminate(conn.connection.dbapi_connection.info.backend_pid)
        else:
            raise sqlite3.OperationalError("database is locked")

    def _terminate(self, pid: int) -> None:
        """The run's server process ends, with the transaction it was in (the INSERT then
        fails with AdminShutdown, as a real failover makes it fail)."""
        url = self.database.engine.url.render_as_string(hide_password=False)
        with psycopg.connect(url.replace("+psycopg", ""), autocommit=True) as admin:
            ended = admin.execute("SELECT pg_terminate_backend(%s, 5000)", [pid]).fetchone()
        assert ended == (True,)


@contextmanager
def _faults(database: Database, *, spare: int, budget: int) -> Iterator[_IterationFaults]:
    faults = _IterationFaults(database, spare=spare, budget=budget)
    event.listen(database.engine, "before_cursor_execute", faults)
    try:
        yield faults
    finally:
        event.remove(database.engine, "before_cursor_execute", faults)


@pytest.fixture(autouse=True)
def _quick_backoff(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transient, "BACKOFF_S", 0.01)  # 0.15 s of pauses per failed write


def _job(database: Database) -> int:
    params = {"type": "expand", "robot": "coman_arm", "queries": QUERIES}
    with database.transaction() as session:
        return int(create_job(session, type="expand", params=params).id)


def _state(database: Database, job_id: int) -> tuple[str, list[str], str | None, list[int]]:
    with database.read() as session:
        job = get_job(session, job_id=job_id)
        rows = [row.iteration for row in list_iterations(session, job_id=job_id)]
        return job.status, list(job.status_history), job.failure_reason, rows


def test_a_transient_fault_is_retried_and_the_job_succeeds(
    database: Database, caplog: pytest.LogCaptureFixture
) -> None:
    job_id = _job(database)
    with caplog.at_level(logging.WARNING), _faults(database, spare=1, budget=2) as faults:
        outcome = run_job(database, job_id, worker="test")
    status, history, reason, rows = _state(database, job_id)
    assert (outcome, status, reason) == ("succeeded", "succeeded", None)
    assert faults.faults == 2  # the second execution's row failed twice, then went in
    assert caplog.text.count("transient database fault") == 2
    assert history == ["queued", "running", "succeeded"]
    assert rows == list(range(len(rows))) and len(rows) >= 2  # no row lost or doubled


def test_a_persistent_fault_interrupts_the_job_and_resume_completes_it(
    database: Database,
) -> None:
    job_id = _job(database)
    with _faults(database, spare=1, budget=1_000) as faults:
        outcome = run_job(database, job_id, worker="test")
    status, history, reason, rows = _state(database, job_id)
    assert (outcome, status, rows) == ("interrupted", "interrupted", [0])
    assert faults.faults == transient.ATTEMPTS  # each try of the second row, then it gave up
    assert reason is not None and "outlasted its retries" in reason, reason
    assert history == ["queued", "running", "interrupted"]

    with database.transaction() as session:  # POST .../resume, once the database is back
        requeue(session, job_id=job_id)
    assert run_job(database, job_id, worker="test") == "succeeded"
    status, history, _, rows = _state(database, job_id)
    assert history == ["queued", "running", "interrupted", "queued", "running", "succeeded"]
    assert rows == list(range(len(rows))) and len(rows) >= 2
