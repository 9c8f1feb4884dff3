"""`cmpdb worker` as a real process on PostgreSQL: its CPU priority and its heartbeat
(issue 28, items 2 and 4)."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable
from pathlib import Path

import psycopg

from server.jobs.distributed import conninfo
from server.settings import Settings
from tests.jobs import processes

#: A worker registers once it has migrated the schema; ~3-6 s on two busy cores.
START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 30.0


def worker_rows(url: str) -> dict[int, object]:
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
