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

Then the sequential job runs once more with the opt-in ``gain_floor: true`` in its params
(the floor of one execution's eq. 10 gain, docs/decisions/execution-gain-floor.md; the other
runs are the paper's eq. 10-11): the same figures as ``expand200_gain_floor_*``.

Last, the sequential job runs once more as the code ran before the compiled core (issue 27):
the numpy per-step loop (CMPDB_NATIVE=0), the GPR likelihood evaluated through sklearn's
kernel objects (``hyper.KernelObjectLikelihood``) with a fit's starts one after the other
(``hyper.FIT_THREADS`` 1) and every learned row loaded again for each round
(``select_examples``). ``expand200_before_*`` are its figures and
``expand200_speedup`` is its wall time over the sequential job's: the same arithmetic to
rounding, so the executions must agree too.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from unittest import mock

import numpy as np
from sqlalchemy import func, select

from db.engine import Database
from db.migrate import upgrade
from db.models import JobIterationRecord
from db.repository.jobs import create_job, get_job
from server.jobs import expand_job
from server.jobs.execute import run_job
from server.jobs.gpr_examples import ExampleSelection, select_examples
from server.learning import native
from server.learning.gpr import hyper
from server.learning.gpr.space import QuerySpace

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


def _expand_job(batch_size: int, *, gain_floor: bool = False) -> dict[str, float]:
    """One expand job of the N_QUERIES queries on a fresh database: its figures.
    ``gain_floor``: the job's opt-in option of that name (False: left out, the default)."""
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
                if gain_floor:
                    params["gain_floor"] = True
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


class _EveryRowEachRound:
    """``ExampleReader``'s interface over ``select_examples``: all rows, every round."""

    def __init__(self, db: Database, *, robot: str, space: QuerySpace) -> None:
        self._db, self._robot, self._space = db, robot, space

    def select(self) -> ExampleSelection:
        return select_examples(self._db, robot=self._robot, space=self._space)


@contextmanager
def _as_before_the_compiled_core() -> Iterator[None]:
    """The numpy per-step loop, the kernel-object likelihood on one thread and a full read
    of the examples per round, restored on exit."""
    saved = os.environ.get(native.ENV_SWITCH)
    os.environ[native.ENV_SWITCH] = "0"
    try:
        with (
            mock.patch.object(hyper, "LIKELIHOOD", hyper.KernelObjectLikelihood),
            mock.patch.object(hyper, "FIT_THREADS", 1),
            mock.patch.object(expand_job, "ExampleReader", _EveryRowEachRound),
        ):
            yield
    finally:
        if saved is None:
            del os.environ[native.ENV_SWITCH]
        else:
            os.environ[native.ENV_SWITCH] = saved


def run() -> dict[str, float]:
    sequential = _expand_job(batch_size=1)
    batched = _expand_job(batch_size=BATCH_SIZE)
    floored = _expand_job(batch_size=1, gain_floor=True)
    with _as_before_the_compiled_core():
        before = _expand_job(batch_size=1)
    figures = {f"expand200_{key}": value for key, value in sequential.items()}
    figures |= {f"expand200_batched_{key}": value for key, value in batched.items()}
    figures |= {f"expand200_gain_floor_{key}": value for key, value in floored.items()}
    figures |= {f"expand200_before_{key}": value for key, value in before.items()}
    figures["expand200_batched_speedup"] = sequential["s"] / batched["s"]
    figures["expand200_speedup"] = before["s"] / sequential["s"]
    return figures
