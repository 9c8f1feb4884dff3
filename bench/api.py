"""REST API latency and throughput with 1,000 CMPs in a temporary SQLite database.

uvicorn runs `cmpdb serve` in a subprocess on 127.0.0.1 (a free port, loopback only); httpx
clients with keep-alive measure

- latency: one connection, requests one after another, p50/p99 [ms];
- throughput: ``CONCURRENCY`` connections in threads, completed requests / wall time [1/s],

for ``GET /api/v1/cmps/{id}`` (random ids) and ``GET /api/v1/cmps?limit=PAGE&offset=...``.
"""

from __future__ import annotations

import random
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from bench.service import serving

N_CMPS = 1_000
N_LATENCY = 2_000
#: Requests per throughput run of GET by id; the list (20 records a page) runs a quarter.
N_THROUGHPUT = 4_000
CONCURRENCY = 4
PAGE = 20
ROBOT = "coman_arm"


def run() -> dict[str, float]:
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite3'}"
        ids = _seed(url)
        with serving(url) as base:
            rng = random.Random(4)
            get_paths = [f"/cmps/{rng.choice(ids)}" for _ in range(N_THROUGHPUT)]
            offsets = [rng.randrange(0, N_CMPS - PAGE) for _ in range(N_THROUGHPUT)]
            list_paths = [f"/cmps?limit={PAGE}&offset={offset}" for offset in offsets]
            figures: dict[str, float] = {}
            runs = (("get", get_paths), ("list", list_paths[: N_THROUGHPUT // 4]))
            for key, paths in runs:
                latencies_ms = _latencies(base, paths[:N_LATENCY])
                figures[f"api_{key}_p50_ms"] = float(np.percentile(latencies_ms, 50))
                figures[f"api_{key}_p99_ms"] = float(np.percentile(latencies_ms, 99))
                figures[f"api_{key}_rps"] = _throughput(base, paths)
            return figures


def _seed(url: str) -> list[int]:
    """Insert N_CMPS CMPs through the repository (one fitted DMP, different queries)."""
    from db.engine import Database
    from db.migrate import upgrade
    from db.models import Provenance
    from db.repository.cmps import create_cmp
    from db.repository.robots import ensure_robot
    from server.learning.cmp import Cmp
    from server.learning.dmp import Dmp
    from server.learning.robots import load_robot

    robot = load_robot(ROBOT)
    t = np.linspace(0.0, 1.0, 200)
    start = robot.home_ee_position_m()
    database = Database.connect(url)
    try:
        upgrade(database.engine)
        rng = np.random.default_rng(4)
        ids = []
        with database.transaction() as session:
            ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=robot.joint_names)
            base_dmp = Dmp.fit(t, start + np.outer(t, [0.1, 0.0, 0.0]), n_basis=30)
            for k in range(N_CMPS):
                query = rng.uniform(-0.1, 0.1, size=2)
                record = create_cmp(
                    session,
                    robot=robot.name,
                    name=f"bench {k}",
                    cmp=Cmp(dmp=base_dmp, tp=None, c=query),
                    query_space="goal_offset",
                    provenance=Provenance.ZERO,
                )
                ids.append(record.id)
        return ids
    finally:
        database.close()


def _latencies(base: str, paths: list[str]) -> list[float]:
    with httpx.Client(base_url=base) as client:
        for path in paths[:50]:  # warm-up: connection, caches, SQLite pages
            client.get(path).raise_for_status()
        latencies_ms = []
        for path in paths:
            started = time.perf_counter()
            client.get(path).raise_for_status()
            latencies_ms.append((time.perf_counter() - started) * 1e3)
    return latencies_ms


def _throughput(base: str, paths: list[str]) -> float:
    chunks = [paths[k::CONCURRENCY] for k in range(CONCURRENCY)]
    errors: list[BaseException] = []

    def worker(chunk: list[str]) -> None:
        try:
            with httpx.Client(base_url=base) as client:
                for path in chunk:
                    client.get(path).raise_for_status()
        except BaseException as exc:  # reported below, after every thread finished
            errors.append(exc)

    threads = [threading.Thread(target=worker, args=(chunk,)) for chunk in chunks]
    started = time.perf_counter()
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    elapsed_s = time.perf_counter() - started
    if errors:
        raise errors[0]
    return len(paths) / elapsed_s
