"""A worker ends with the service that started it, by either guard of
``server.jobs.parent_death`` alone, and the embedded runner's workers are not ended by the
parent-death signal while their service lives (it fires when the forking *thread* ends)."""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.repository.jobs import get_job
from server.api.main import create_app
from server.jobs.embedded import EmbeddedRunner
from server.jobs.parent_death import PARENT_POLL_S
from tests.jobs.conftest import jobs_settings, reach_body
from tests.jobs.processes import REPO_ROOT, poll, start_time

#: An orphan is gone within this [s]: the signal ends it at once, the watch thread within
#: PARENT_POLL_S (0.25 s); the rest is margin for 2 loaded cores.
ORPHAN_LIMIT_S = 3.0
_CHILD = """
import os, sys, time
from server.jobs import parent_death
parent = os.getppid()
if sys.argv[1] == "signal":  # the kernel's guard alone
    assert parent_death._arm_parent_death_signal()
else:  # the watch thread alone, as where prctl is missing
    parent_death._arm_parent_death_signal = lambda: False
    assert not parent_death.follow_parent(parent)
print(os.getpid(), flush=True)
while True:
    sum(range(10_000))  # busy, as a worker in the middle of a job
"""
_PARENT = """
import subprocess, sys, time
subprocess.Popen([sys.executable, "-c", sys.argv[1], sys.argv[2]])
time.sleep(600)
"""


@pytest.mark.parametrize("guard", ["signal", "watch"])
def test_a_worker_ends_with_its_parent(guard: str) -> None:
    parent = subprocess.Popen(
        [sys.executable, "-c", textwrap.dedent(_PARENT), textwrap.dedent(_CHILD), guard],
        cwd=REPO_ROOT,
        stdout=subprocess.PIPE,
        start_new_session=True,
    )
    try:
        assert parent.stdout is not None
        child = int(parent.stdout.readline())
        born = start_time(child)
        assert born is not None
        time.sleep(2 * PARENT_POLL_S)
        assert start_time(child) == born  # it lives while its parent does
        parent.send_signal(signal.SIGKILL)
        killed_at = time.monotonic()
        poll(lambda: start_time(child) != born, ORPHAN_LIMIT_S, f"{guard}: the orphan to end")
        gone_s = time.monotonic() - killed_at
    finally:
        parent.kill()
        parent.wait(timeout=10)
        if start_time(child) == born:
            subprocess.run(["kill", "-9", str(child)], check=False)
    print(f"{guard}: the orphan ended {gone_s:.3f} s after its parent")
    assert gone_s < ORPHAN_LIMIT_S


def test_workers_outlive_the_thread_that_started_the_runner(tmp_path) -> None:
    settings = jobs_settings(tmp_path, job_runner="none")  # the job waits, queued
    with TestClient(create_app(settings)) as client:
        cmp_id = client.post("/api/v1/cmps", json=reach_body((0.14, 0.0, 0.0))).json()["id"]
        job_id = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()
    database = Database.connect(settings.database_url)
    runner = EmbeddedRunner(settings.database_url, workers=1)
    try:
        # start() takes up the queued job; the thread that called it ends at once (as the
        # API's thread-pool threads may): the worker must not die with it.
        starter = threading.Thread(target=runner.start, args=(database,))
        starter.start()
        starter.join()

        def status() -> str | None:
            with database.read() as session:
                job = get_job(session, job_id=job_id["id"])
                return job.status if job.status not in ("queued", "running") else None

        assert poll(status, 120.0, "the job to finish") == "succeeded"
        assert runner.ready()[0]
    finally:
        runner.close()
        database.close()
