"""Load: 50 concurrent clients for 30 s against `cmpdb serve` while a job learns.

The service (uvicorn, embedded runner, a temporary SQLite file with 1,000 untrained and 200
learned CMPs) runs in a subprocess on a loopback port. ``CLIENTS`` asyncio clients, each
with its own keep-alive connection, send requests back to back for ``DURATION_S``, each
picking one of: list a page of CMPs, get a CMP, generalize at a random 4-D query, health.
The clients are :class:`bench.wire.WireClient` (asyncio + httptools), not httpx: httpx spent
1.0-1.8 ms of the generator's CPU per request, five times what the service spends on a
plain route, on the same two cores (``load_client_cores`` shows the generator's share).
A learning job (1.5 s reach, e_c out of reach) runs meanwhile. Every request loop is
bounded in time and only talks to 127.0.0.1.

Keys: ``load_rps`` (completed requests / wall time), ``load_errors`` (non-2xx or transport
errors), ``load_first_generalize_ms`` (the GPR fit after a start, before the clients),
``load_job_executions_per_s`` (the job's progress meanwhile),
``load_p50_ms_<op>`` and ``load_p99_ms_<op>`` per operation; where the time goes:
``load_server_cpu_ms_per_request``, ``load_server_cores`` and ``load_client_cores`` (the
API's and this generator's share of a core), and ``load_server_cpu_ms_<op>`` (one request
at a time).
"""

from __future__ import annotations

import asyncio
import random
import tempfile
import time
from pathlib import Path

import httptools
import httpx
import numpy as np

from bench.api import _seed as seed_untrained
from bench.gpr import HI, LO
from bench.gpr_http import _seed as seed_learned
from bench.service import cpu_seconds, serving_process
from bench.wire import WireClient, WireResponse

CLIENTS = 50
DURATION_S = 30.0
N_LEARNED = 200
OPS = ("list", "get", "generalize", "health")
PER_OP_REQUESTS = 300


def run() -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-load-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'load.sqlite3'}"
        ids = seed_untrained(url)
        rng = np.random.default_rng(7)
        learned = LO + rng.uniform(size=(N_LEARNED, 4)) * (HI - LO)
        seed_learned(url, learned, create_robot=False)
        with serving_process(url) as (base, server):
            job_id = _start_job(base)
            # Steady state is measured: the one GPR fit after a start (the first generalize)
            # is timed on its own, as load_first_generalize_ms, before the clients start.
            first_ms = asyncio.run(_first_requests(base, ids))
            server_cpu_s, client_cpu_s = cpu_seconds(server.pid), time.process_time()
            executions_before = _executions(base, job_id)
            latencies, errors, wall_s = asyncio.run(_load(base, ids))
            job_executions = _executions(base, job_id) - executions_before
            server_cpu_s = cpu_seconds(server.pid) - server_cpu_s
            client_cpu_s = time.process_time() - client_cpu_s
            per_op_ms = asyncio.run(_server_cpu_per_op(base, ids, server.pid))
    requests = sum(len(v) for v in latencies.values())
    figures = {"load_rps": requests / wall_s}
    figures["load_errors"] = float(errors)
    figures["load_first_generalize_ms"] = first_ms
    # The job beside the load runs niced (Settings.job_nice): it goes on, more slowly.
    figures["load_job_executions_per_s"] = job_executions / wall_s
    # Where the time goes: the API process's own CPU per request (its job runs in worker
    # processes, not counted), and the share of a core it and this load generator used.
    # 1000 / load_server_cpu_ms_per_request is what one uvicorn process could serve.
    figures["load_server_cpu_ms_per_request"] = 1e3 * server_cpu_s / max(requests, 1)
    figures["load_server_cores"] = server_cpu_s / wall_s
    figures["load_client_cores"] = client_cpu_s / wall_s
    figures.update({f"load_server_cpu_ms_{op}": ms for op, ms in per_op_ms.items()})
    for op, values in latencies.items():
        figures[f"load_p50_ms_{op}"] = float(np.percentile(values, 50))
        figures[f"load_p99_ms_{op}"] = float(np.percentile(values, 99))
    return figures


def _executions(base: str, job_id: int) -> int:
    response = httpx.get(f"{base}/jobs/{job_id}", timeout=30.0)
    response.raise_for_status()
    return int(response.json()["iterations_done"])


def _start_job(base: str, offset_x_m: float = 0.14) -> int:
    from server.learning.demos import min_jerk_demo
    from server.learning.robots import load_robot

    home = load_robot("coman_arm").home_ee_position_m()
    goal = home + np.array([offset_x_m, 0.0, 0.0])
    times, positions = min_jerk_demo(home, goal, 1.5, 200.0)
    body = {
        "robot": "coman_arm",
        "name": "load",
        "query": [offset_x_m, 0.0],
        "query_space": "goal_offset",
        "demonstration": {"times": times.tolist(), "positions": positions.tolist()},
    }
    with httpx.Client(base_url=base, timeout=30.0) as client:
        created = client.post("/cmps", json=body)
        created.raise_for_status()
        learn = {
            "type": "learn",
            "cmp_id": created.json()["id"],
            "e_c": 1e-9,
            "max_iterations": 100,
        }
        job = client.post("/jobs", json=learn)
        job.raise_for_status()
        return int(job.json()["id"])


async def _load(
    base: str, ids: list[int], *, clients: int = CLIENTS, duration_s: float = DURATION_S
) -> tuple[dict[str, list[float]], int, float]:
    latencies: dict[str, list[float]] = {op: [] for op in OPS}
    errors = 0
    started = time.perf_counter()
    deadline = started + duration_s

    async def client_loop(seed: int) -> None:
        nonlocal errors
        rng = random.Random(seed)
        async with WireClient(base, timeout_s=10.0) as client:
            while time.perf_counter() < deadline:
                op = rng.choice(OPS)
                sent = time.perf_counter()
                try:
                    response = await _request(client, op, rng, ids)
                    ok = response.is_success
                except (OSError, TimeoutError, httptools.HttpParserError):
                    ok = False
                if ok:
                    latencies[op].append((time.perf_counter() - sent) * 1e3)
                else:
                    errors += 1

    await asyncio.gather(*(client_loop(seed) for seed in range(clients)))
    return latencies, errors, time.perf_counter() - started


async def _first_requests(base: str, ids: list[int]) -> float:
    """One request of each operation; returns the first generalize's latency [ms]."""
    rng = random.Random(98)
    async with WireClient(base, timeout_s=60.0) as client:
        first_ms = 0.0
        for op in OPS:
            sent = time.perf_counter()
            response = await _request(client, op, rng, ids)
            if not response.is_success:
                raise RuntimeError(f"load: {op} answered {response.status_code}")
            if op == "generalize":
                first_ms = (time.perf_counter() - sent) * 1e3
    return first_ms


async def _server_cpu_per_op(base: str, ids: list[int], pid: int) -> dict[str, float]:
    """The API process's CPU per request of each operation, one request at a time [ms]."""
    rng = random.Random(99)
    costs = {}
    async with WireClient(base, timeout_s=10.0) as client:
        for op in OPS:
            await _request(client, op, rng, ids)  # warm: GPR fitted, connection open
            before = cpu_seconds(pid)
            for _ in range(PER_OP_REQUESTS):
                response = await _request(client, op, rng, ids)
                if not response.is_success:
                    raise RuntimeError(f"load: {op} answered {response.status_code}")
            costs[op] = 1e3 * (cpu_seconds(pid) - before) / PER_OP_REQUESTS
    return costs


async def _request(client: WireClient, op: str, rng: random.Random, ids: list[int]) -> WireResponse:
    if op == "list":
        return await client.get(f"/cmps?limit=20&offset={rng.randrange(0, 900)}")
    if op == "get":
        return await client.get(f"/cmps/{rng.choice(ids)}")
    if op == "generalize":
        query = [lo + rng.random() * (hi - lo) for lo, hi in zip(LO, HI, strict=True)]
        return await client.post("/generalize", json={"robot": "coman_arm", "query": query})
    return await client.get("/health")
