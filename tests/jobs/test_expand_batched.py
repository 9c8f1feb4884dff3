"""A batched expand job (issue 15): rounds of queries learned side by side through
``run_job``, per-query results in query order, cancellation, and resume after a kill."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from db.engine import Database
from db.migrate import upgrade
from db.models import CmpRecord, JobIterationRecord
from db.repository.jobs import create_job, get_job, interrupt_running, list_iterations, requeue
from server.api.schemas.jobs import MAX_BATCH_SIZE, ExpandJobCreate
from server.jobs.execute import run_job

#: (dx, dy, duration_s, payload_kg): 0.5 s reaches keep the job to a few seconds. With
#: batch_size 3 the rounds are [0, 1, 2], [3] (query 4 has another payload) and [4].
QUERIES = [
    [0.1, 0.0, 0.5, 0.0],
    [0.0, 0.1, 0.5, 0.0],
    [-0.1, 0.0, 0.5, 0.0],
    [0.07, 0.07, 0.5, 0.0],
    [0.0, -0.1, 0.5, 0.2],
]
E_C_MEAN_M = 1e-3  # the default e_c: 1 mm mean error per step


class _Killed(BaseException):
    """A worker killed mid-job: nothing in run_job catches it, the job stays running."""


@pytest.fixture
def database(tmp_path) -> Iterator[Database]:
    db = Database.connect(f"sqlite:///{tmp_path / 'batched.sqlite3'}")
    upgrade(db.engine)
    yield db
    db.close()


def _job(db: Database, batch_size: int) -> int:
    params = {"type": "expand", "robot": "coman_arm", "queries": QUERIES, "batch_size": batch_size}
    with db.transaction() as session:
        return create_job(session, type="expand", params=params).id


def _state(db: Database, job_id: int) -> tuple[dict[str, Any], list[JobIterationRecord]]:
    with db.read() as session:
        job = get_job(session, job_id=job_id)
        summary = {
            "status": job.status,
            "query_results": list(job.query_results),
            "result_cmp_ids": list(job.result_cmp_ids),
        }
        rows = list_iterations(session, job_id=job_id)
        session.expunge_all()
    return summary, rows


def _n_examples(db: Database, cmp_ids: list[int]) -> list[int]:
    with db.read() as session:
        return [int(session.get(CmpRecord, i).meta["n_examples"]) for i in cmp_ids]  # type: ignore[union-attr]


def test_batch_size_is_opt_in_and_bounded() -> None:
    body = {"type": "expand", "robot": "coman_arm", "queries": QUERIES}
    assert ExpandJobCreate.model_validate(body).batch_size == 1  # the paper's, by default
    assert ExpandJobCreate.model_validate({**body, "batch_size": MAX_BATCH_SIZE}).batch_size == 64
    for refused in (0, MAX_BATCH_SIZE + 1, 2.5):
        with pytest.raises(ValidationError, match="batch_size"):
            ExpandJobCreate.model_validate({**body, "batch_size": refused})


def test_a_batched_job_learns_rounds_side_by_side(database: Database) -> None:
    job_id = _job(database, batch_size=3)
    assert run_job(database, job_id) == "succeeded"
    job, rows = _state(database, job_id)
    results = job["query_results"]
    assert [r["index"] for r in results] == list(range(len(QUERIES)))  # query order
    assert all(r["outcome"] != "failed" and r["final_mean_error_m"] < E_C_MEAN_M for r in results)
    assert job["result_cmp_ids"] == [r["cmp_id"] for r in results]
    # Each round generalizes from the CMPs stored before it, none of its own.
    assert _n_examples(database, job["result_cmp_ids"]) == [0, 0, 0, 3, 4]
    # Side by side: the first execution of each of round 1's queries before any second one.
    assert [row.query_index for row in rows[:3]] == [0, 1, 2]
    assert [row.iteration for row in rows] == list(range(len(rows)))
    for r in results:  # one row per execution, under its own query
        assert sum(row.query_index == r["index"] for row in rows) == r["executions"]


def test_cancel_takes_effect_between_executions_of_a_round(database: Database) -> None:
    job_id = _job(database, batch_size=3)
    seen: list[int] = []

    def after_each_execution() -> bool:
        seen.append(1)
        return len(seen) >= 2

    assert run_job(database, job_id, should_abort=after_each_execution) == "cancelled"
    job, rows = _state(database, job_id)
    # Cancelled after the second execution's row, while its round was still running.
    assert len(rows) == 2 and job["query_results"] == []


def _kill_in_second_round(db: Database, job_id: int) -> Callable[[], bool]:
    def should_abort() -> bool:
        job, rows = _state(db, job_id)
        if len(job["query_results"]) >= 3 and any(r.query_index >= 3 for r in rows):
            raise _Killed
        return False

    return should_abort


@pytest.mark.parametrize("batch_size", [1, 3])
def test_resume_goes_on_from_the_persisted_results_and_tps(
    database: Database, batch_size: int
) -> None:
    job_id = _job(database, batch_size)
    with pytest.raises(_Killed):
        run_job(database, job_id, should_abort=_kill_in_second_round(database, job_id))
    before, rows_before = _state(database, job_id)
    assert before["status"] == "running" and len(before["query_results"]) == 3
    with database.transaction() as session:  # what a service restart, then POST resume, do
        assert interrupt_running(session) == [job_id]
        requeue(session, job_id=job_id)
    assert run_job(database, job_id) == "succeeded"
    after, rows = _state(database, job_id)
    results = after["query_results"]
    assert results[:3] == before["query_results"]  # kept, not learned again
    assert [r["index"] for r in results] == list(range(len(QUERIES)))
    assert len(set(after["result_cmp_ids"])) == len(QUERIES)
    assert [row.iteration for row in rows] == list(range(len(rows)))  # the count goes on
    resumed = rows[len(rows_before) :]
    assert min(row.query_index for row in resumed) == 3
    # Nothing learned is lost: query 3 goes on from the TP its last persisted row left.
    last = [row for row in rows_before if row.query_index == 3][-1]
    first = next(row for row in resumed if row.query_index == 3)
    np.testing.assert_array_equal(first.trajectory["tp_executed_w"], last.tp_w)  # type: ignore[index]
    # Every execution of a resumed query counts in its results, and its rows number on
    # (they restarted at 0 after a takeover: duplicates, and executions 2 for 4 rows).
    for r in results:
        mine = [row.query_iteration for row in rows if row.query_index == r["index"]]
        assert mine == list(range(len(mine))) and len(mine) == r["executions"], r
