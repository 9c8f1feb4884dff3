"""Database expansion at scale: one expand job of 200 queries on coman_arm, empty database.

The queries are goal offsets drawn uniformly (seeded) from the 14 cm disk of the paper's
reaching experiment. The job runs in this process exactly as a worker runs it
(``server.jobs.execute.run_job``): each query starts from the GPR estimate over the CMPs
stored so far (eq. 15-16) and is stored at once if that meets e_c (1 mm), or learned.

Keys: ``expand200_s`` (wall time of the job), ``expand200_executions`` (every execution,
checks included), ``expand200_zero_shot_fraction`` (queries stored without learning), and
``expand200_failed`` (queries without a CMP). The same 200 queries then run as one job with
``batch_size`` BATCH_SIZE (rounds learned side by side, each generalized from the CMPs
stored before the round, on a fresh database): the same figures as ``expand200_batched_*``,
and ``expand200_batched_speedup``, the sequential wall time over the batched one, both
measured in this run.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from sqlalchemy import func, select

from db.engine import Database
from db.migrate import upgrade
from db.models import JobIterationRecord
from db.repository.jobs import create_job, get_job
from server.jobs.execute import run_job

N_QUERIES = 200
RADIUS_M = 0.14
#: Queries per round of the batched job.
BATCH_SIZE = 8


def queries(n: int = N_QUERIES, seed: int = 200) -> list[list[float]]:
    """``n`` offsets uniform on the disk of radius RADIUS_M (the area, not the radius)."""
    rng = np.random.default_rng(seed)
    radius = RADIUS_M * np.sqrt(rng.uniform(size=n))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=n)
    return np.column_stack([radius * np.cos(angle), radius * np.sin(angle)]).round(4).tolist()


def _expand_job(batch_size: int) -> dict[str, float]:
    """One expand job of the N_QUERIES queries on a fresh database: its figures."""
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-expand-") as tmp:
        database = Database.connect(f"sqlite:///{Path(tmp) / 'expand.sqlite3'}")
        try:
            upgrade(database.engine)
            with database.transaction() as session:
                params = {
                    "type": "expand",
                    "robot": "coman_arm",
                    "queries": queries(),
                    "batch_size": batch_size,
                }
                job_id = create_job(session, type="expand", params=params).id
            started = time.perf_counter()
            status = run_job(database, job_id)
            wall_s = time.perf_counter() - started
            with database.read() as session:
                results = list(get_job(session, job_id=job_id).query_results)
                executions = session.scalar(
                    select(func.count()).where(JobIterationRecord.job_id == job_id)
                )
        finally:
            database.close()
    if len(results) != N_QUERIES:
        raise RuntimeError(f"expand200: job ended {status} after {len(results)} queries")
    zero_shot = sum(1 for r in results if r["outcome"] == "stored_generalized")
    failed = sum(1 for r in results if r["outcome"] == "failed")
    return {
        "s": wall_s,
        "executions": float(executions or 0),
        "zero_shot_fraction": zero_shot / N_QUERIES,
        "failed": float(failed),
    }


def run() -> dict[str, float]:
    sequential = _expand_job(batch_size=1)
    batched = _expand_job(batch_size=BATCH_SIZE)
    figures = {f"expand200_{key}": value for key, value in sequential.items()}
    figures |= {f"expand200_batched_{key}": value for key, value in batched.items()}
    figures["expand200_batched_speedup"] = sequential["s"] / batched["s"]
    return figures
