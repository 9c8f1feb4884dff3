"""No NaN reaches an iteration row, on either backend (PostgreSQL would store it)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from db.engine import Database
from db.repository import jobs as repo
from server.experiments.reach import reach_offsets_m
from server.jobs.claim import JobRun
from server.jobs.progress import Progress
from server.learning.demos import reach_dmp
from server.learning.errors import InvalidInputError
from server.learning.learner import LearningConfig, learn
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for

METRICS = {
    "e_p": 1.0,
    "mean_error_m": 1e-3,
    "max_error_m": 2e-3,
    "final_error_m": 5e-4,
    "peak_torque_nm": 3.0,
}


def _job(database: Database) -> int:
    with database.transaction() as session:
        return int(repo.create_job(session, type="learn", params={}).id)


@pytest.mark.parametrize("key", sorted(METRICS))
def test_add_iteration_refuses_a_non_finite_metric(database: Database, key: str) -> None:
    job_id = _job(database)
    with (
        pytest.raises(InvalidInputError, match=f"metrics.{key}"),
        database.transaction() as session,
    ):
        repo.add_iteration(
            session,
            job_id=job_id,
            iteration=0,
            query_index=0,
            query_iteration=0,
            metrics={**METRICS, key: math.nan},
            tp_w=[[0.0, 1.0]],
            trajectory=None,
        )
    with pytest.raises(InvalidInputError, match="tp_w"), database.transaction() as session:
        repo.add_iteration(
            session,
            job_id=job_id,
            iteration=0,
            query_index=0,
            query_iteration=0,
            metrics=METRICS,
            tp_w=[[0.0, math.inf]],
            trajectory=None,
        )
    with database.read() as session:
        assert repo.count_iterations(session, job_id=job_id) == 0


def test_progress_stores_finite_iterations_and_skips_a_diverged_one(database: Database) -> None:
    robot = load_robot("coman_arm")
    (plan,) = plans_for(robot, [reach_dmp(robot, reach_offsets_m(1)[0])])
    with make_engine(robot) as engine:
        (result,) = learn(engine, [plan], config=LearningConfig(max_iterations=1))
    (log,) = result.trace
    job_id = _job(database)
    run = JobRun.start(database, job_id, "test")
    assert run is not None
    progress = Progress(run)
    progress.record(0, plan, log)
    diverged = dataclasses.replace(log, e_p=math.nan, path_m=log.path_m * math.nan)
    progress.record(0, plan, diverged)
    with database.read() as session:
        rows = repo.list_iterations(session, job_id=job_id)
    assert [row.e_p for row in rows] == [pytest.approx(log.e_p, rel=1e-12)]
    assert progress.iteration == 1  # the skipped one takes no row index
