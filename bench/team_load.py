"""Team load: 30 clients against `cmpdb serve` on PostgreSQL while 3 `cmpdb worker`
processes each learn a job on the same host, at CMPDB_JOB_NICE 0 and 10 (issue 28, item 4).

The service is team mode (``job_runner=procrastinate``) on a throwaway PostgreSQL database
seeded as bench/load.py seeds its SQLite one (1,000 untrained and 200 learned CMPs). Three
phases of ``DURATION_S`` each, with bench/load.py's clients and operations: no jobs (the
baseline: 3 idle workers), then 3 workers at nice 0 and 3 at nice 10, each running one
learning job (1.5 s reach, e_c out of reach) for the whole phase. Jobs are cancelled and the
nice-0 workers stopped before the nice-10 ones start. Needs PostgreSQL
(CMPDB_BENCH_POSTGRES_URL, else root@ or postgres@127.0.0.1:5432/test, as the tests).

Keys, per phase ``idle``, ``nice0``, ``nice10``: ``team_load_p50_ms_<phase>`` and
``team_load_p99_ms_<phase>`` (every operation together), ``team_load_rps_<phase>``,
``team_load_errors_<phase>``, and for the job phases ``team_load_job_executions_per_s_<phase>``
(the 3 jobs' progress together).
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import numpy as np
import psycopg

from bench.api import _seed as seed_untrained
from bench.gpr import HI, LO
from bench.gpr_http import _seed as seed_learned
from bench.load import _executions, _load, _start_job
from bench.service import serving_process

CLIENTS = 30
JOBS = 3
DURATION_S = 12.0
N_LEARNED = 200
#: Reaches of 14, 12 and 10 cm: three CMPs of their own.
OFFSETS_M = (0.14, 0.12, 0.10)
_ADMIN_CANDIDATES = (
    "postgresql://root@127.0.0.1:5432/test",
    "postgresql://postgres@127.0.0.1:5432/test",
)


def run() -> dict[str, float]:
    with _throwaway_database() as url:
        # The first workers start (and migrate) while the database is seeded and the API
        # starts: nothing is measured yet. Idle, they only poll the queue.
        workers = _start_workers(url, nice=0)
        try:
            ids = seed_untrained(url)
            rng = np.random.default_rng(7)
            learned = LO + rng.uniform(size=(N_LEARNED, 4)) * (HI - LO)
            seed_learned(url, learned, create_robot=False)
            with serving_process(url, env={"CMPDB_JOB_RUNNER": "procrastinate"}) as (base, _):
                asyncio.run(_load(base, ids, clients=1, duration_s=1.0))  # GPR fitted, warm
                figures = _phase("idle", base, ids)
                figures |= _jobs_phase(0, base, ids)
                _stop_workers(workers)
                workers = _start_workers(url, nice=10)
                figures |= _jobs_phase(10, base, ids)
        finally:
            _stop_workers(workers)
    return figures


def _jobs_phase(nice: int, base: str, ids: list[int]) -> dict[str, float]:
    """The clients' phase while each worker (at ``nice``) learns a job of its own."""
    jobs = [_start_job(base, offset) for offset in OFFSETS_M]
    _wait_running(base, jobs)
    before = sum(_executions(base, job) for job in jobs)
    figures = _phase(f"nice{nice}", base, ids)
    done = sum(_executions(base, job) for job in jobs) - before
    figures[f"team_load_job_executions_per_s_nice{nice}"] = done / DURATION_S
    _cancel(base, jobs)
    return figures


def _phase(name: str, base: str, ids: list[int]) -> dict[str, float]:
    latencies, errors, wall_s = asyncio.run(
        _load(base, ids, clients=CLIENTS, duration_s=DURATION_S)
    )
    every = np.concatenate([np.asarray(v) for v in latencies.values() if v])
    return {
        f"team_load_p50_ms_{name}": float(np.percentile(every, 50)),
        f"team_load_p99_ms_{name}": float(np.percentile(every, 99)),
        f"team_load_rps_{name}": every.size / wall_s,
        f"team_load_errors_{name}": float(errors),
    }


def _start_workers(url: str, *, nice: int) -> list[subprocess.Popen[bytes]]:
    command = [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url]
    env = {**os.environ, "CMPDB_JOB_NICE": str(nice), "CMPDB_LOG_LEVEL": "WARNING"}
    return [
        subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        for _ in range(JOBS)
    ]


def _stop_workers(workers: list[subprocess.Popen[bytes]]) -> None:
    """SIGTERM, once their jobs are cancelled: idle, they stop at once."""
    exited = [worker.returncode for worker in workers if worker.poll() is not None]
    for worker in workers:
        worker.terminate()
    for worker in workers:
        try:
            worker.wait(timeout=30)
        except subprocess.TimeoutExpired:
            worker.kill()
            worker.wait()
    if exited:  # a figure measured without all of its jobs is no figure
        raise RuntimeError(f"team_load: workers exited during the run ({exited})")


def _wait_running(base: str, jobs: list[int], timeout_s: float = 120.0) -> None:
    """Until every job has run one execution: each is on a worker of its own by then."""
    deadline = time.monotonic() + timeout_s
    while not all(_executions(base, job) > 0 for job in jobs):
        if time.monotonic() > deadline:
            raise RuntimeError("team_load: the jobs did not start")
        time.sleep(0.5)


def _cancel(base: str, jobs: list[int], timeout_s: float = 60.0) -> None:
    with httpx.Client(base_url=base, timeout=30.0) as client:
        for job in jobs:
            client.post(f"/jobs/{job}/cancel")
        deadline = time.monotonic() + timeout_s
        while any(client.get(f"/jobs/{job}").json()["status"] == "running" for job in jobs):
            if time.monotonic() > deadline:
                raise RuntimeError("team_load: the jobs did not stop")
            time.sleep(0.5)


@contextmanager
def _throwaway_database() -> Iterator[str]:
    """A new empty database on the machine's PostgreSQL, dropped afterwards: its URL."""
    admin = _admin_url()
    name = f"cmpdb_bench_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(admin, autocommit=True) as connection:
        connection.execute(f'CREATE DATABASE "{name}"')  # type: ignore[arg-type]
    try:
        yield "postgresql+psycopg://" + admin.split("://", 1)[1].rsplit("/", 1)[0] + f"/{name}"
    finally:
        with psycopg.connect(admin, autocommit=True) as connection:
            connection.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')  # type: ignore[arg-type]


def _admin_url() -> str:
    override = os.environ.get("CMPDB_BENCH_POSTGRES_URL")
    for url in [override] if override else _ADMIN_CANDIDATES:
        try:
            with psycopg.connect(url.replace("+psycopg", ""), connect_timeout=3):
                return url.replace("+psycopg", "")
        except psycopg.Error:
            continue
    raise RuntimeError("team_load needs PostgreSQL (set CMPDB_BENCH_POSTGRES_URL)")
