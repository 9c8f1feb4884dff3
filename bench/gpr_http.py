"""POST /api/v1/generalize over HTTP with 1,000 learned CMPs in a temporary SQLite database.

The CMPs are ``bench.gpr``'s synthetic ones (4-D ``goal_duration_payload``, 30 DMP bases x
3 DOF, 4 joints x 30 TP bases), inserted through the repository. uvicorn runs `cmpdb serve`
in a subprocess on a free 127.0.0.1 port; one keep-alive httpx client measures

- ``gpr_http_first_s_1000``: the first query (loads the 1,000 rows and fits the GPR);
- ``gpr_http_query_p50/p99_ms_1000``: cached queries one after another (random queries);
- ``gpr_http_persist_p50/p99_ms_1000``: ``persist: true`` (adds an untrained CMP, no refit);
- ``gpr_http_refit_s_1000``: the first query after one more learned CMP was written by
  another process (this one): the version token changes and the model is refitted once.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from bench.gpr import HI, LO, synthetic_cmp
from bench.service import serving

N_CMPS = 1_000
N_QUERIES = 1_000
N_PERSIST = 200
N_WARMUP = 20
ROBOT = "coman_arm"
SPACE = "goal_duration_payload"


def run() -> dict[str, float]:
    rng = np.random.default_rng(5)
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-gpr-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.sqlite3'}"
        _seed(url, LO + rng.uniform(size=(N_CMPS, 4)) * (HI - LO))
        with serving(url) as base:
            queries = (LO + rng.uniform(size=(N_QUERIES + N_PERSIST + 2, 4)) * (HI - LO)).tolist()
            figures: dict[str, float] = {}
            with httpx.Client(base_url=base, timeout=120.0) as client:
                figures["gpr_http_first_s_1000"] = _timed(client, queries[0]) / 1e3
                for query in queries[1 : 1 + N_WARMUP]:
                    _timed(client, query)
                cached = [_timed(client, q) for q in queries[1 : 1 + N_QUERIES]]
                figures["gpr_http_query_p50_ms_1000"] = float(np.percentile(cached, 50))
                figures["gpr_http_query_p99_ms_1000"] = float(np.percentile(cached, 99))
                persisted = [
                    _timed(client, q, persist=True)
                    for q in queries[1 + N_QUERIES : 1 + N_QUERIES + N_PERSIST]
                ]
                figures["gpr_http_persist_p50_ms_1000"] = float(np.percentile(persisted, 50))
                figures["gpr_http_persist_p99_ms_1000"] = float(np.percentile(persisted, 99))
                _seed(url, np.array([queries[-1]]), create_robot=False)
                figures["gpr_http_refit_s_1000"] = _timed(client, queries[-2]) / 1e3
            return figures


def _timed(client: httpx.Client, query: list[float], *, persist: bool = False) -> float:
    """One POST /generalize [ms]; raises unless it answered 200 (201 with persist)."""
    started = time.perf_counter()
    response = client.post("/generalize", json={"robot": ROBOT, "query": query, "persist": persist})
    elapsed_ms = (time.perf_counter() - started) * 1e3
    response.raise_for_status()
    if persist != (response.status_code == 201):
        raise RuntimeError(f"unexpected {response.status_code}: {response.text[:200]}")
    return elapsed_ms


def _seed(url: str, queries: np.ndarray, *, create_robot: bool = True) -> None:
    """Insert learned synthetic CMPs at ``queries`` Shape (n, 4) through the repository."""
    from db.engine import Database
    from db.migrate import upgrade
    from db.models import CmpStatus, Provenance
    from db.repository.cmps import create_cmp
    from db.repository.robots import ensure_robot
    from server.learning.robots import load_robot

    database = Database.connect(url)
    try:
        if create_robot:
            upgrade(database.engine)
        with database.transaction() as session:
            if create_robot:
                robot = load_robot(ROBOT)
                ensure_robot(session, name=ROBOT, dof=robot.dof, joint_names=robot.joint_names)
            for k, query in enumerate(queries):
                create_cmp(
                    session,
                    robot=ROBOT,
                    name=f"bench learned {k}",
                    cmp=synthetic_cmp(query),
                    query_space=SPACE,
                    provenance=Provenance.ZERO,
                    status=CmpStatus.LEARNED,
                    e_p=0.01,
                    mean_error_m=1e-4,
                )
    finally:
        database.close()
