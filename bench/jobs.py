"""API responsiveness while a learning job runs: GET /api/v1/health latency, idle vs during.

`cmpdb serve` (uvicorn, embedded runner with one worker process, a temporary SQLite file)
runs in a subprocess on a free loopback port. One keep-alive httpx client sends
``N_REQUESTS`` health requests one after another, first with no job (idle), then while a
driver thread keeps learning jobs running back to back (coman_arm 1 s reach, e_c out of
reach so each runs all ``MAX_ITERATIONS`` executions). A sample counts as
"during a job" when it was sent between a job's ``started_at`` and ``finished_at`` (the
server's timestamps, same clock): the worker-process start-up (imports) is not a job.

Keys: ``health_p50_during_job_ms``, ``health_p99_during_job_ms``, ``health_p99_idle_ms``,
``health_p50_idle_ms``, ``health_during_job_samples`` (goal of issue 6: p99 <= 20 ms), with
the live view on as `cmpdb serve` runs by default; the same keys ending ``_no_viewer`` with
the view off (``--viewer-port 0``).
"""

from __future__ import annotations

import tempfile
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench.service import free_port, serving

N_REQUESTS = 2_000
N_WARMUP = 50
REACH_DURATION_S = 1.0
MAX_ITERATIONS = 60
#: At most this many jobs back to back (the request count bounds the run anyway).
MAX_JOBS = 10
E_C_UNREACHABLE_M = 1e-9


def run() -> dict[str, float]:
    figures = _measure(viewer=True)  # the service as `cmpdb serve` starts it
    # The live view's threads share the API process (and its GIL): the same run without
    # them tells how much of the latency is theirs.
    without = _measure(viewer=False)
    figures.update({f"{key}_no_viewer": value for key, value in without.items()})
    return figures


def _measure(*, viewer: bool) -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-jobs-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'jobs.sqlite3'}"
        viewer_port = free_port() if viewer else 0
        job_env = {"CMPDB_JOB_RUNNER": "embedded", "CMPDB_JOB_WORKERS": "1"}
        with (
            serving(url, viewer_port=viewer_port, env=job_env) as base,
            httpx.Client(base_url=base, timeout=10.0) as client,
        ):
            cmp_id = _create_cmp(client)
            idle = [latency for _sent, latency in _health_samples(client, N_REQUESTS)]
            driver = _JobDriver(base, cmp_id)
            driver.start()
            driver.first_running.wait(timeout=120)
            samples = _health_samples(client, N_REQUESTS)
            driver.stop()
            windows = driver.windows(client)
    during = [latency for sent, latency in samples if any(a <= sent <= b for a, b in windows)]
    if len(during) < N_REQUESTS // 4:
        raise RuntimeError(f"only {len(during)} health samples fell inside a running job")
    return {
        "health_p50_idle_ms": float(np.percentile(idle, 50)),
        "health_p99_idle_ms": float(np.percentile(idle, 99)),
        "health_p50_during_job_ms": float(np.percentile(during, 50)),
        "health_p99_during_job_ms": float(np.percentile(during, 99)),
        "health_during_job_samples": float(len(during)),
    }


def _health_samples(client: httpx.Client, n: int) -> list[tuple[float, float]]:
    """(wall-clock send time [s], latency [ms]) of ``n`` sequential GET /health."""
    for _ in range(N_WARMUP):
        client.get("/health").raise_for_status()
    samples = []
    for _ in range(n):
        sent = time.time()
        started = time.perf_counter()
        client.get("/health").raise_for_status()
        samples.append((sent, (time.perf_counter() - started) * 1e3))
    return samples


class _JobDriver(threading.Thread):
    """Keeps one learning job running at a time until stopped (its own HTTP client)."""

    def __init__(self, base: str, cmp_id: int) -> None:
        super().__init__(daemon=True)
        self.base, self.cmp_id = base, cmp_id
        self.job_ids: list[int] = []
        self.first_running = threading.Event()
        self._stop_requested = threading.Event()
        self.error: BaseException | None = None

    def run(self) -> None:
        body = {
            "type": "learn",
            "cmp_id": self.cmp_id,
            "e_c": E_C_UNREACHABLE_M,
            "max_iterations": MAX_ITERATIONS,
        }
        try:
            with httpx.Client(base_url=self.base, timeout=10.0) as client:
                while not self._stop_requested.is_set() and len(self.job_ids) < MAX_JOBS:
                    response = client.post("/jobs", json=body)
                    response.raise_for_status()
                    job_id = int(response.json()["id"])
                    self.job_ids.append(job_id)
                    while True:  # 10 Hz status polls: part of the load a client puts on
                        job = client.get(f"/jobs/{job_id}").json()
                        if job["status"] == "running" and job["iterations_done"] >= 1:
                            self.first_running.set()
                        if job["status"] not in ("queued", "running"):
                            break
                        time.sleep(0.1)
        except BaseException as exc:  # re-raised by stop(), in the bench's thread
            self.error = exc
        finally:
            self.first_running.set()

    def stop(self) -> None:
        self._stop_requested.set()
        self.join(timeout=120)
        if self.error is not None:
            raise self.error

    def windows(self, client: httpx.Client) -> list[tuple[float, float]]:
        """[started_at, finished_at] of every job that ran, as wall-clock seconds."""
        spans = []
        for job_id in self.job_ids:
            job: dict[str, Any] = client.get(f"/jobs/{job_id}").json()
            if job["started_at"] and job["finished_at"]:
                spans.append((_epoch_s(job["started_at"]), _epoch_s(job["finished_at"])))
        return spans


def _epoch_s(stamp: str) -> float:
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def _create_cmp(client: httpx.Client) -> int:
    from server.learning.demos import min_jerk_demo
    from server.learning.robots import load_robot

    home = load_robot("coman_arm").home_ee_position_m()
    times, positions = min_jerk_demo(home, home + np.array([0.14, 0.0, 0.0]), REACH_DURATION_S)
    body = {
        "robot": "coman_arm",
        "name": "bench reach",
        "query": [0.14, 0.0],
        "query_space": "goal_offset",
        "demonstration": {"times": times.tolist(), "positions": positions.tolist()},
    }
    response = client.post("/cmps", json=body)
    response.raise_for_status()
    return int(response.json()["id"])
