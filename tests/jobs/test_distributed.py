"""Team mode: two `cmpdb worker --burst` processes on the machine's real PostgreSQL.

A queue of learning jobs is deferred through the API (``job_runner="procrastinate"``); the
two workers share it. The first job deferred is a *blocker*: a learning job that only ends
when cancelled (max_iterations 1000, e_c out of reach), so whichever worker takes it stays
busy and the other one must take the short jobs. That makes "both workers took a job"
guaranteed rather than a race. The blocker is then cancelled through the API (the job's flag
plus procrastinate's abort).
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import psycopg
import pytest
from fastapi.testclient import TestClient

from db.repository.jobs import create_job, get_job
from server.api.main import create_app
from server.api.routes.jobs import PROCRASTINATE_ID
from server.jobs.distributed import TASK, conninfo
from server.settings import Settings
from tests.jobs.conftest import finished, reach_body, wait_for

REPO_ROOT = Path(__file__).resolve().parents[2]
#: Short jobs: 0.5 s reaches, at most 3 executions each.
SHORT_OFFSETS_M = [(0.14, 0.0, 0.0), (0.0, 0.14, 0.0), (-0.14, 0.0, 0.0), (0.0, -0.14, 0.0)]
SHORT_MAX_ITERATIONS = 3
#: The blocker: the reference engine runs a 0.5 s reach in ~25 ms; with e_c = 1 nm it was
#: measured to run 60 executions without diverging (learning keeps improving at the default
#: lambda), far longer than the short jobs need. It is created through the repository
#: because the API caps max_iterations at 100.
BLOCKER_MAX_ITERATIONS = 1000
WORKERS_TIMEOUT_S = 45.0

pytestmark = pytest.mark.slow


def _poll(check: Callable[[], Any], timeout_s: float, what: str, interval_s: float = 0.02) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(interval_s)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _queue_rows(url: str) -> list[dict[str, Any]]:
    """procrastinate's own view: one row per deferred task, plus its start events."""
    with psycopg.connect(conninfo(url)) as connection:
        rows = connection.execute(
            "SELECT j.id, (j.args->>'job_id')::int, j.status::text, j.attempts, j.worker_id,"
            " j.task_name,"
            " (SELECT count(*) FROM procrastinate_events e"
            "   WHERE e.job_id = j.id AND e.type = 'started'),"
            " (SELECT count(*) FROM procrastinate_events e"
            "   WHERE e.job_id = j.id AND e.type = 'abort_requested')"
            " FROM procrastinate_jobs j ORDER BY j.id"
        ).fetchall()
    keys = ("id", "job_id", "status", "attempts", "worker_id", "task", "starts", "aborts")
    return [dict(zip(keys, row, strict=True)) for row in rows]


def _start_worker(url: str, log_path: Path) -> subprocess.Popen[bytes]:
    command = [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url, "--burst"]
    with log_path.open("wb") as log:
        return subprocess.Popen(command, cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT)


def _defer_blocker(client: TestClient, cmp_id: int) -> int:
    params = {
        "type": "learn",
        "cmp_id": cmp_id,
        "init": "zero",
        "e_c": 1e-9,
        "max_iterations": BLOCKER_MAX_ITERATIONS,
        "engine": "reference",
        "robot": "coman_arm",
    }
    database = client.app.state.db  # type: ignore[attr-defined]
    with database.transaction() as session:
        job_id = create_job(session, type="learn", params=params).id
    queue_id = client.app.state.runner.submit(job_id)  # type: ignore[attr-defined]
    with database.transaction() as session:  # what POST /jobs stores, so cancel can abort
        record = get_job(session, job_id=job_id)
        record.params = {**record.params, PROCRASTINATE_ID: queue_id}
    return int(job_id)


def test_two_workers_run_every_job_exactly_once_and_cancel_aborts(
    fresh_db_url: Callable[[str], str], tmp_path: Path
) -> None:
    url = fresh_db_url("postgresql")  # skipped without PostgreSQL; fails when CI=true
    settings = Settings(database_url=url, viewer_port=0, job_runner="procrastinate")
    logs = [tmp_path / f"worker{i}.log" for i in range(2)]
    with TestClient(create_app(settings)) as client:
        cmp_ids = []
        for i, offset in enumerate([(0.14, 0.0, 0.0), *SHORT_OFFSETS_M]):
            response = client.post("/api/v1/cmps", json=reach_body(offset, f"reach{i}"))
            assert response.status_code == 201, response.text
            cmp_ids.append(response.json()["id"])
        blocker = _defer_blocker(client, cmp_ids[0])  # first in the queue
        shorts = []
        for cmp_id in cmp_ids[1:]:
            body = {"type": "learn", "cmp_id": cmp_id, "max_iterations": SHORT_MAX_ITERATIONS}
            accepted = client.post("/api/v1/jobs", json=body)
            assert accepted.status_code == 202, accepted.text
            shorts.append(accepted.json()["id"])
        # Every job is queued before any worker starts: a --burst worker exits on an empty queue.
        workers = [_start_worker(url, log) for log in logs]
        try:
            holder: dict[int, int] = {}  # cmpdb job id -> procrastinate worker id seen on it

            def shorts_done() -> bool:
                for row in _queue_rows(url):
                    if row["status"] == "doing" and row["worker_id"] is not None:
                        holder[row["job_id"]] = row["worker_id"]
                jobs = [client.get(f"/api/v1/jobs/{job_id}").json() for job_id in shorts]
                return all(finished(job) for job in jobs)

            _poll(shorts_done, WORKERS_TIMEOUT_S, "the short jobs")
            running = client.get(f"/api/v1/jobs/{blocker}").json()
            assert running["status"] == "running", running  # still busy: it never ends alone
            assert client.post(f"/api/v1/jobs/{blocker}/cancel").status_code == 202
            # Counted once the flag is committed: at most the execution in flight follows.
            at_cancel = client.get(f"/api/v1/jobs/{blocker}").json()["iterations_done"]
            cancelled = wait_for(client, blocker, finished, timeout_s=WORKERS_TIMEOUT_S)
            for worker in workers:
                worker.wait(timeout=WORKERS_TIMEOUT_S)
        finally:
            for worker in workers:
                if worker.poll() is None:
                    worker.kill()
                    worker.wait()
        output = "\n".join(log.read_text(errors="replace") for log in logs)
        assert [worker.returncode for worker in workers] == [0, 0], output
        jobs = {job_id: client.get(f"/api/v1/jobs/{job_id}").json() for job_id in shorts}
        iterations = {
            job_id: client.get(f"/api/v1/jobs/{job_id}/iterations?limit=200").json()["data"]
            for job_id in [blocker, *shorts]
        }
        database = client.app.state.db  # type: ignore[attr-defined]
        with database.read() as session:
            records = {j: get_job(session, job_id=j) for j in [blocker, *shorts]}
            history = {j: list(r.status_history) for j, r in records.items()}
            holders = {j: r.worker for j, r in records.items()}

    # Cancel: the flag stops it within one execution; procrastinate's abort was requested.
    assert cancelled["status"] == "cancelled", cancelled
    assert cancelled["iterations_done"] <= at_cancel + 1
    assert cancelled["iterations_done"] < BLOCKER_MAX_ITERATIONS
    for job in jobs.values():
        # Finished by converging or by its limit of 3 executions, never by a crash.
        assert job["status"] in ("succeeded", "failed"), job
        if job["status"] == "failed":
            assert f"after {SHORT_MAX_ITERATIONS} executions" in job["failure_reason"], job
        assert 1 <= job["iterations_done"] <= SHORT_MAX_ITERATIONS
    queue = {row["job_id"]: row for row in _queue_rows(url)}
    assert sorted(queue) == sorted([blocker, *shorts])  # one task per job, none extra
    for job_id, row in queue.items():
        # Exactly once, in cmpdb's tables and in procrastinate's.
        assert history[job_id].count("running") == 1, history[job_id]
        rows = [r["iteration"] for r in iterations[job_id]]
        assert rows == list(range(len(rows))), rows  # 0..n-1, no gap, no duplicate
        assert holders[job_id] == f"procrastinate:{row['id']}"
        assert row == {**row, "task": TASK, "status": "succeeded", "attempts": 1, "starts": 1}
        assert row["aborts"] == (1 if job_id == blocker else 0)
    params = {job_id: job["params"] for job_id, job in jobs.items()}
    assert all(params[j][PROCRASTINATE_ID] == queue[j]["id"] for j in shorts)
    # Both worker processes took jobs: the blocker's holder never ran a short job.
    assert blocker in holder and len(holder) >= 2, holder
    assert len(set(holder.values())) == 2, holder
    assert all(holder[j] != holder[blocker] for j in shorts if j in holder), holder


def test_cancel_of_a_queued_distributed_job_drops_its_task(
    fresh_db_url: Callable[[str], str],
) -> None:
    url = fresh_db_url("postgresql")
    settings = Settings(database_url=url, viewer_port=0, job_runner="procrastinate")
    with TestClient(create_app(settings)) as client:
        cmp_id = client.post("/api/v1/cmps", json=reach_body((0.14, 0.0, 0.0))).json()["id"]
        job_id = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()["id"]
        assert client.post(f"/api/v1/jobs/{job_id}/cancel").json()["status"] == "cancelled"
    (row,) = _queue_rows(url)
    # No worker will ever start it: procrastinate cancelled the task before anyone took it.
    assert (row["job_id"], row["status"], row["starts"]) == (job_id, "cancelled", 0)
