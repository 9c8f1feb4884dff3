"""A dead worker costs nothing (issue 12, fix 2): an expand job of 8 queries survives a
SIGKILL of the process running it, with exactly one CMP per query.

Team mode: two `cmpdb worker` processes on PostgreSQL; the one running the job is killed
after 3 executions and the other takes the job over (procrastinate's heartbeats and stalled
jobs) within 60 s, going on from the persisted iterations. Embedded mode: `cmpdb serve` is
killed with its worker processes; after a restart the job is `interrupted` and resume
completes it.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from bench.service import free_port, wait_until_up
from db.engine import Database
from db.models import CmpRecord
from db.repository.jobs import get_job
from server.api.main import create_app
from server.settings import Settings

REPO_ROOT = Path(__file__).resolve().parents[2]
#: 8 queries of (dx, dy, duration, payload): 3 s reaches keep each execution ~0.1-0.2 s, so
#: the job is still early when it is killed after 3 executions.
ANGLES = 2.0 * np.pi * np.arange(8) / 8
QUERIES = [[0.1 * np.cos(a), 0.1 * np.sin(a), 3.0, 0.0] for a in ANGLES]
TAKEOVER_LIMIT_S = 60.0
#: The numpy reference engine: the compiled exact loop could end the job before the kill.
SLOW = {"engine": "reference"}

pytestmark = [pytest.mark.slow, pytest.mark.failover]


def _poll(check: Callable[[], object], timeout_s: float, what: str) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _finished(fetch: Callable[[], dict]) -> dict:
    """The job ``fetch`` returns, once it is no longer queued or running (at most 180 s)."""

    def done() -> dict | None:
        job = fetch()
        return job if job["status"] not in ("queued", "running") else None

    return _poll(done, 180.0, "the job to finish")  # type: ignore[return-value]


def _expand_cmps(url: str, job_id: int) -> Counter[str]:
    """Names of the CMPs the job stored (expand-<job>-<query>), with how often each."""
    database = Database.connect(url)
    try:
        with database.read() as session:
            names = session.scalars(
                select(CmpRecord.name).where(CmpRecord.source_job_id == job_id)
            ).all()
    finally:
        database.close()
    return Counter(names)


def _job_row(url: str, job_id: int) -> tuple[str, list[str]]:
    database = Database.connect(url)
    try:
        with database.read() as session:
            record = get_job(session, job_id=job_id)
            return record.status, list(record.status_history)
    finally:
        database.close()


def _worker(url: str, log_path: Path) -> subprocess.Popen[bytes]:
    command = [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url]
    with log_path.open("wb") as log:
        return subprocess.Popen(
            command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
        )


def _kill(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGKILL)  # the process and anything it started
        process.wait(timeout=10)


def test_team_mode_takes_over_the_job_of_a_killed_worker(fresh_db_url, tmp_path) -> None:
    url = fresh_db_url("postgresql")  # skipped without PostgreSQL; fails when CI=true
    settings = Settings(database_url=url, viewer_port=0, job_runner="procrastinate")
    with TestClient(create_app(settings)) as client:
        first = _worker(url, tmp_path / "a.log")
        second = None
        try:
            body = {"type": "expand", "robot": "coman_arm", "queries": QUERIES, **SLOW}
            job_id = client.post("/api/v1/jobs", json=body).json()["id"]

            def executions() -> int:
                return int(client.get(f"/api/v1/jobs/{job_id}").json()["iterations_done"])

            _poll(lambda: executions() >= 3, 60.0, "3 executions on the first worker")
            second = _worker(url, tmp_path / "b.log")
            _kill(first)
            killed_at, done_at_kill = time.monotonic(), executions()

            def running_again() -> bool:
                status, history = _job_row(url, job_id)
                return status == "running" and history.count("running") == 2

            _poll(running_again, TAKEOVER_LIMIT_S, "the second worker to take the job over")
            takeover_s = time.monotonic() - killed_at
            print(f"takeover after {takeover_s:.1f} s, {done_at_kill} executions done at the kill")
            job = _finished(lambda: client.get(f"/api/v1/jobs/{job_id}").json())
        finally:
            _kill(first)
            if second is not None:
                _kill(second)
    logs = "\n".join(p.read_text(errors="replace") for p in tmp_path.glob("*.log"))
    assert job["status"] == "succeeded", (job, logs)
    assert takeover_s < TAKEOVER_LIMIT_S  # measured ~25 s (20 s of silence + a 5 s poll)
    assert "taken over" in logs
    names = _expand_cmps(url, job_id)
    assert sorted(names) == [f"expand-{job_id}-{i}" for i in range(8)]  # none lost
    assert set(names.values()) == {1}  # none doubled
    assert len(job["result_cmp_ids"]) == len(set(job["result_cmp_ids"])) == 8
    assert job["iterations_done"] > done_at_kill  # it went on from what was persisted


def test_embedded_mode_resumes_a_job_after_kill_9(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'crash.sqlite3'}"
    port = free_port()
    command = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(port)]
    command += ["--database-url", url, "--viewer-port", "0"]
    base = f"http://127.0.0.1:{port}/api/v1"
    import httpx

    def serve(log: str) -> subprocess.Popen[bytes]:
        with (tmp_path / log).open("wb") as out:
            server = subprocess.Popen(
                command, cwd=REPO_ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
            )
        wait_until_up(base, server)
        return server

    server = serve("serve1.log")
    try:
        body = {"type": "expand", "robot": "coman_arm", "queries": QUERIES, **SLOW}
        job_id = httpx.post(f"{base}/jobs", json=body).json()["id"]
        _poll(
            lambda: httpx.get(f"{base}/jobs/{job_id}").json()["iterations_done"] >= 3,
            60.0,
            "3 executions",
        )
    finally:
        _kill(server)  # kill -9 of the service and its worker processes
    server = serve("serve2.log")
    try:
        assert httpx.get(f"{base}/jobs/{job_id}").json()["status"] == "interrupted"
        assert httpx.post(f"{base}/jobs/{job_id}/resume").status_code == 202
        job = _finished(lambda: httpx.get(f"{base}/jobs/{job_id}").json())
    finally:
        server.terminate()
        server.wait(timeout=20)
    assert job["status"] == "succeeded", job
    names = _expand_cmps(url, job_id)
    assert sorted(names) == [f"expand-{job_id}-{i}" for i in range(8)]
    assert set(names.values()) == {1}
