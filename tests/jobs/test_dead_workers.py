"""Embedded mode: a dead worker is noticed, and no worker outlives its service (issue 28).

Before: a SIGKILL of the worker running a job left the job ``running`` for good, /ready
answered 503 ("pool is broken") and every later POST /jobs a 500 after committing a queued
job; a SIGKILL of `cmpdb serve` alone left its workers alive with parent 1, writing the job.
"""

from __future__ import annotations

import os
import signal
import time
from collections import Counter

import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from db.engine import Database
from db.models import CmpRecord
from server.api.main import create_app
from tests.jobs.conftest import finished, jobs_settings, reach_body, wait_for
from tests.jobs.processes import alive, descendants, job_row, kill_tree, poll, serve

#: 4 queries of (dx, dy, duration, payload): 1.5 s reaches, ~4 executions each, so the job
#: is still early when it is killed after 2 executions.
ANGLES = 2.0 * np.pi * np.arange(4) / 4
QUERIES = [[0.1 * np.cos(a), 0.1 * np.sin(a), 1.5, 0.0] for a in ANGLES]
#: The numpy reference engine: the compiled exact loop could finish the job between two polls.
EXPAND = {"type": "expand", "robot": "coman_arm", "queries": QUERIES, "engine": "reference"}
#: A dead worker's job is interrupted within this [s]: the supervisor wakes on the process's
#: end at once (measured 0.01-0.05 s); the rest is margin for 2 loaded cores.
INTERRUPT_LIMIT_S = 5.0
#: Every worker of a killed service is gone within this [s]: the parent-death signal ends
#: them at once (measured 0.04-0.08 s for the worker and multiprocessing's resource
#: tracker), the watch thread within 0.25 s; the rest is margin.
ORPHAN_LIMIT_S = 5.0

pytestmark = [pytest.mark.slow, pytest.mark.failover]


def _expand_cmps(database: Database, job_id: int) -> Counter[str]:
    """Names of the CMPs the job stored (expand-<job>-<query>), with how often each."""
    with database.read() as session:
        statement = select(CmpRecord.name).where(CmpRecord.source_job_id == job_id)
        return Counter(session.scalars(statement).all())


def _worker_pid(url: str, job_id: int) -> int:
    status, worker, _, _ = job_row(url, job_id)
    assert status == "running" and worker is not None and worker.startswith("embedded:")
    return int(worker.removeprefix("embedded:"))


def test_a_killed_worker_interrupts_its_job_and_the_next_jobs_run(tmp_path) -> None:
    settings = jobs_settings(tmp_path, job_workers=1)  # the second job waits for the first
    url = settings.database_url
    with TestClient(create_app(settings)) as client:
        posted = []
        posted.append(client.post("/api/v1/jobs", json=EXPAND))
        cmp = client.post("/api/v1/cmps", json=reach_body((0.14, 0.0, 0.0), "a")).json()["id"]
        posted.append(client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp}))
        expand_id, waiting_id = (response.json()["id"] for response in posted)
        wait_for(client, expand_id, lambda job: job["iterations_done"] >= 2, timeout_s=120)
        pid = _worker_pid(url, expand_id)
        assert client.get(f"/api/v1/jobs/{waiting_id}").json()["status"] == "queued"
        os.kill(pid, signal.SIGKILL)
        killed_at = time.monotonic()
        job = wait_for(client, expand_id, lambda j: j["status"] != "running", INTERRUPT_LIMIT_S)
        interrupted_s = time.monotonic() - killed_at
        ready = client.get("/api/v1/ready")
        # The job that waited behind it runs on a fresh process, and so does a new one.
        waited = wait_for(client, waiting_id, finished)
        other = client.post("/api/v1/cmps", json=reach_body((0.0, 0.14, 0.0), "b")).json()["id"]
        posted.append(client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": other}))
        new = wait_for(client, posted[-1].json()["id"], finished)
        posted.append(client.post(f"/api/v1/jobs/{expand_id}/resume"))
        resumed = wait_for(client, expand_id, finished, timeout_s=180)
        names = _expand_cmps(client.app.state.db, expand_id)  # type: ignore[attr-defined]
    print(f"interrupted {interrupted_s:.3f} s after the kill: {job['failure_reason']}")
    assert job["status"] == "interrupted", job
    assert f"(pid {pid}) was killed by SIGKILL" in job["failure_reason"]
    assert interrupted_s < INTERRUPT_LIMIT_S
    assert ready.status_code == 200, ready.text
    assert [response.status_code for response in posted] == [202, 202, 202, 202]
    assert waited["status"] == "succeeded" and new["status"] == "succeeded"
    assert _worker_pid_of_finished(url, waiting_id) != pid
    assert resumed["status"] == "succeeded", resumed
    assert job_row(url, expand_id)[2] == [
        "queued",
        "running",
        "interrupted",
        "queued",
        "running",
        "succeeded",
    ]
    assert sorted(names) == [f"expand-{expand_id}-{i}" for i in range(len(QUERIES))]
    assert set(names.values()) == {1}  # one CMP per query: none lost, none doubled


def _worker_pid_of_finished(url: str, job_id: int) -> int:
    worker = job_row(url, job_id)[1]
    assert worker is not None
    return int(worker.removeprefix("embedded:"))


def test_killing_the_service_alone_ends_its_workers(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'orphans.sqlite3'}"
    server, base = serve(url, tmp_path / "serve1.log")
    tree: dict[int, int] = {}
    try:
        job_id = httpx.post(f"{base}/jobs", json=EXPAND).json()["id"]

        def executions() -> int:
            return int(httpx.get(f"{base}/jobs/{job_id}").json()["iterations_done"])

        poll(lambda: executions() >= 2, 120.0, "2 executions")
        pid = _worker_pid(url, job_id)
        tree = descendants(server.pid)
        assert pid in tree, tree
        server.send_signal(signal.SIGKILL)  # the service's pid only, not its group
        killed_at = time.monotonic()
        server.wait(timeout=10)
        poll(lambda: not alive(tree), ORPHAN_LIMIT_S, f"the service's children {tree} to end")
        gone_s = time.monotonic() - killed_at
        at_kill = job_row(url, job_id)
        time.sleep(1.0)  # an orphan would go on writing the job
        assert job_row(url, job_id) == at_kill
    finally:
        kill_tree(server.pid, tree)
    print(f"{len(tree)} child process(es) gone {gone_s:.3f} s after the kill")
    assert gone_s < ORPHAN_LIMIT_S
    server, base = serve(url, tmp_path / "serve2.log")
    try:
        job = httpx.get(f"{base}/jobs/{job_id}").json()
        assert job["status"] == "interrupted", job
        assert httpx.post(f"{base}/jobs/{job_id}/resume").status_code == 202

        def done() -> dict | None:
            job = httpx.get(f"{base}/jobs/{job_id}").json()
            return job if finished(job) else None

        job = poll(done, 180.0, "the resumed job to finish")  # type: ignore[assignment]
    finally:
        tree = descendants(server.pid)
        server.terminate()
        server.wait(timeout=20)
        kill_tree(server.pid, tree)
    assert job["status"] == "succeeded", job
    database = Database.connect(url)
    try:
        names = _expand_cmps(database, job_id)
    finally:
        database.close()
    assert sorted(names) == [f"expand-{job_id}-{i}" for i in range(len(QUERIES))]
    assert set(names.values()) == {1}
