"""`cmpdb worker` as a real process on PostgreSQL: its CPU priority and its heartbeat
(issue 28, items 2 and 4).

The heartbeat test terminates every backend of the worker while its heartbeat is in flight:
it holds the worker's row locked so that the next heartbeat waits on it, terminates the
worker's connections (named "cmpdb worker PID"), and releases the row. Terminating idle
connections alone rarely hits a query: procrastinate's pool replaces them unseen.
"""

from __future__ import annotations

import functools
import os
import signal
from collections.abc import Callable
from datetime import datetime
from pathlib import Path

import psycopg
import pytest

from server.jobs.distributed import HEARTBEAT_S, LOST_S, conninfo
from server.jobs.heartbeat import EXIT_HEARTBEAT_LOST
from server.settings import Settings
from tests.jobs import processes

#: A worker registers once it has migrated the schema; ~3-6 s on two busy cores.
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0
ROUNDS = 3
#: Its heartbeat is written again 1 s after the failed one (RETRY_S), or it exits by LOST_S;
#: plus 3 s of scheduling on a loaded machine.
RECOVER_S = LOST_S + 3.0


def worker_rows(url: str) -> dict[int, datetime]:
    """procrastinate's live workers: id -> last heartbeat (empty before its schema exists)."""
    try:
        with psycopg.connect(conninfo(url)) as connection:
            rows = connection.execute("SELECT id, last_heartbeat FROM procrastinate_workers")
            return dict(rows.fetchall())
    except psycopg.errors.UndefinedTable:
        return {}


def stop(worker: processes.subprocess.Popen[bytes]) -> None:
    if worker.poll() is None:
        worker.send_signal(signal.SIGTERM)
        try:
            worker.wait(timeout=STOP_TIMEOUT_S)
        except processes.subprocess.TimeoutExpired:
            worker.kill()
            worker.wait()


@pytest.mark.slow  # a worker process: not in make test-fast
def test_worker_runs_at_the_job_niceness(
    fresh_db_url: Callable[[str], str], tmp_path: Path
) -> None:
    url = fresh_db_url("postgresql")
    # 7, not the default 10: the worker read the setting. Niceness adds to the parent's.
    expected = min(os.getpriority(os.PRIO_PROCESS, 0) + 7, 19)
    worker = processes.worker(url, tmp_path / "worker.log", CMPDB_JOB_NICE="7")
    try:
        processes.poll(lambda: worker_rows(url) or worker.poll() is not None, START_TIMEOUT_S,
                       "the worker to register")  # fmt: skip
        assert worker.poll() is None, (tmp_path / "worker.log").read_text()
        niceness = processes.thread_niceness(worker.pid)
        assert len(niceness) >= 2  # the main thread and at least one pool thread
        assert set(niceness.values()) == {expected}, niceness  # every thread, exactly
    finally:
        stop(worker)


def test_job_niceness_defaults_to_10() -> None:
    assert Settings.model_fields["job_nice"].default == 10  # the and compose's value


def _terminate_during_a_heartbeat(url: str, pid: int, worker_id: int) -> int:
    """Terminate the backends of worker process ``pid`` while its heartbeat waits on a lock;
    returns how many were terminated."""
    name = f"cmpdb worker {pid}"
    with (
        psycopg.connect(conninfo(url)) as holder,
        psycopg.connect(conninfo(url), autocommit=True) as admin,
    ):
        holder.execute("SELECT 1 FROM procrastinate_workers WHERE id = %s FOR UPDATE", (worker_id,))

        def waiting() -> bool:
            row = admin.execute(
                "SELECT count(*) FROM pg_stat_activity"
                " WHERE application_name = %s AND wait_event_type = 'Lock'",
                (name,),
            ).fetchone()
            return bool(row and row[0])

        processes.poll(waiting, HEARTBEAT_S + 5.0, "the heartbeat to wait on the row lock")
        row = admin.execute(
            "SELECT count(pg_terminate_backend(pid)) FROM pg_stat_activity"
            " WHERE application_name = %s",
            (name,),
        ).fetchone()
        holder.rollback()  # the row is free again: the next heartbeat can be written
    return int(row[0]) if row else 0


def _recovery(
    url: str, worker: processes.subprocess.Popen[bytes], worker_id: int, before: datetime
) -> str | None:
    """ "exited", "beating" once the heartbeat is newer than ``before``, or None (not yet)."""
    if worker.poll() is not None:
        return "exited"
    beat = worker_rows(url).get(worker_id)
    return "beating" if beat is not None and beat > before else None


@pytest.mark.slow
def test_terminated_backends_the_heartbeat_comes_back_or_the_worker_exits(
    fresh_db_url: Callable[[str], str], tmp_path: Path
) -> None:
    url = fresh_db_url("postgresql")
    log = tmp_path / "worker.log"
    outcomes = []
    worker = processes.worker(url, log)
    try:
        for _ in range(ROUNDS):
            rows = processes.poll(lambda: worker_rows(url), START_TIMEOUT_S, "a worker row")
            worker_id, before = max(rows.items())  # type: ignore[attr-defined]
            terminated = _terminate_during_a_heartbeat(url, worker.pid, worker_id)
            assert terminated >= 2  # the blocked heartbeat and the LISTEN connection at least

            recovered = functools.partial(_recovery, url, worker, worker_id, before)
            outcome = processes.poll(recovered, RECOVER_S, "a heartbeat, or the worker's exit")
            outcomes.append(outcome)
            # exited: its heartbeat lost for LOST_S, or its queue's LISTEN connection gone
            # first; both exit EX_TEMPFAIL. Then its supervisor's part: a new worker.
            if outcome == "exited":
                assert worker.returncode == EXIT_HEARTBEAT_LOST, log.read_text()
                assert "cmpdb worker exits" in log.read_text()
                worker = processes.worker(url, log)
            else:
                assert worker_rows(url)[worker_id] > before  # the same worker, alive
    finally:
        stop(worker)
    assert len(outcomes) == ROUNDS, outcomes
