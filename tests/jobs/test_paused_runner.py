"""A paused runner (issue 28): a process running an expand job is stopped, its job is taken
over and run by another, and the first one is woken while the second still runs. It must
write nothing more: the job ends ``succeeded`` once, with one CMP per query, and ``failed``
never appears in its history. Both backends; the runner is tests/jobs/paused_runner.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from sqlalchemy import select

from db.engine import Database
from db.models import CmpRecord
from db.repository.jobs import create_job, get_job, list_iterations, take_over
from server.jobs.execute import run_job
from tests.jobs.paused_runner import WORKER
from tests.jobs.processes import REPO_ROOT, poll, process_state

# SIGSTOP past a takeover: not in make test-fast
pytestmark = [pytest.mark.slow, pytest.mark.failover]

#: Three 0.5 s reaches (dx, dy, duration_s, payload_kg): a job of a few seconds.
QUERIES = [[0.1, 0.0, 0.5, 0.0], [0.0, 0.1, 0.5, 0.0], [-0.1, 0.0, 0.5, 0.0]]


def _job(database: Database) -> int:
    params = {"type": "expand", "robot": "coman_arm", "queries": QUERIES}
    with database.transaction() as session:
        return int(create_job(session, type="expand", params=params).id)


def _history(database: Database, job_id: int) -> list[str]:
    with database.read() as session:
        return list(get_job(session, job_id=job_id).status_history)


@pytest.mark.parametrize("point", ["iteration", "store"])
def test_a_paused_runner_writes_nothing_after_its_job_was_taken_over(
    database: Database, db_url: str, point: str, tmp_path: Path
) -> None:
    job_id = _job(database)
    log_path = tmp_path / "paused.log"
    command = [sys.executable, "-m", "tests.jobs.paused_runner", db_url, str(job_id), point]
    with log_path.open("wb") as log:
        paused = subprocess.Popen(command, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=log)
    try:
        poll(lambda: process_state(paused.pid) == "T", 90.0, "the runner to pause")
        with database.transaction() as session:  # its worker went silent: the takeover
            assert take_over(session, job_id=job_id, worker=WORKER)
        with ThreadPoolExecutor(1) as pool:
            successor = pool.submit(run_job, db_url, job_id, worker="successor")
            poll(lambda: _history(database, job_id).count("running") == 2, 30.0, "the claim")
            os.kill(paused.pid, signal.SIGCONT)  # it wakes while the successor runs
            out, _ = paused.communicate(timeout=60)
            outcome = successor.result(timeout=120)
    finally:
        if paused.poll() is None:
            paused.kill()
            paused.wait()
    log_text = log_path.read_text(errors="replace")
    report = json.loads(out.decode().splitlines()[-1])

    assert report["outcome"] == "superseded" and report["paused"], log_text
    assert "superseded" in log_text
    assert report["after"] == {"changed": 0, "commits": 0}, log_text  # nothing after waking
    assert report["before"]["commits"] >= 2  # its claim and a write: the counting works
    assert outcome == "succeeded"
    with database.read() as session:
        job = get_job(session, job_id=job_id)
        rows = [row.iteration for row in list_iterations(session, job_id=job_id)]
        names = Counter(
            session.scalars(select(CmpRecord.name).where(CmpRecord.source_job_id == job_id))
        )
        status, history, cmp_ids = job.status, list(job.status_history), list(job.result_cmp_ids)
    assert status == "succeeded"
    assert history == ["queued", "running", "queued", "running", "succeeded"]  # no "failed"
    assert names == Counter(f"expand-{job_id}-{i}" for i in range(len(QUERIES)))  # one each
    assert len(cmp_ids) == len(set(cmp_ids)) == len(QUERIES)
    assert rows == list(range(len(rows)))  # every execution once: no gap, no duplicate
