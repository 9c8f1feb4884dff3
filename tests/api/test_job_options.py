"""POST /jobs checks a job's learning options with the core's own rules (LearningParams, and
LearningConfig per movement) before it is queued: a 422 naming the option, no job stored,
instead of a 202 that fails in the worker (issue 22)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.jobs.runners import NoRunner
from server.learning.rls import P0_RANGE
from tests.utils import cmp_create_body

JOBS = "/api/v1/jobs"


@pytest.fixture
def queued_only(api: TestClient) -> Iterator[TestClient]:
    """``api`` with submitted jobs left queued: nothing runs."""
    state = api.app.state  # type: ignore[attr-defined]
    runner, state.runner = state.runner, NoRunner()
    yield api
    state.runner = runner


def _steps(api: TestClient, duration_s: float) -> int:
    """L of eq. 14 for a movement of ``duration_s`` on coman_arm (its control step)."""
    dt_s = api.get("/api/v1/robots/coman_arm").json()["timestep"]
    return round(duration_s / dt_s)


def _refused(api: TestClient, body: dict[str, Any]) -> tuple[str, str]:
    before = api.get(JOBS).json()["count"]
    response = api.post(JOBS, json=body)
    assert response.status_code == 422, response.text
    assert api.get(JOBS).json()["count"] == before  # nothing stored
    (error,) = response.json()["errors"]
    return error["field"], error["detail"]


def test_e_c_is_a_mean_of_at_most_10_cm_per_step(queued_only: TestClient) -> None:
    cmp_id = queued_only.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]  # 1 s
    n = _steps(queued_only, 1.0)
    learn = {"type": "learn", "cmp_id": cmp_id}
    field, detail = _refused(queued_only, {**learn, "e_c": 0.1 * n * 1.01})
    assert field == "e_c"
    assert detail.startswith("e_c / L must lie in (0, 0.1] m, the mean error per step of eq. 14")
    assert f"over cmp {cmp_id}'s movement's L = {n} steps is 0.101 m per step" in detail
    # e_c / L underflows to 0: the worker's "mean_error_m: must be a finite number > 0".
    field, detail = _refused(queued_only, {**learn, "e_c": 5e-324})
    assert field == "e_c" and "is 0 m per step" in detail, detail
    accepted = queued_only.post(JOBS, json={**learn, "e_c": 0.1 * n})  # the bound itself
    assert accepted.status_code == 202, accepted.text


def test_an_expand_job_checks_e_c_on_its_shortest_movement(queued_only: TestClient) -> None:
    # (dx, dy, duration_s, payload_kg): 5 s and 0.5 s movements.
    queries = [[0.1, 0.0, 5.0, 0.0], [0.0, 0.1, 0.5, 0.0]]
    n_short = _steps(queued_only, 0.5)
    e_c = 0.12 * n_short  # 0.012 m per step over the 5 s one, 0.12 m over the 0.5 s one
    body = {"type": "expand", "robot": "coman_arm", "queries": queries, "e_c": e_c}
    field, detail = _refused(queued_only, body)
    assert field == "e_c" and f"over query 1's movement's L = {n_short} steps" in detail


@pytest.mark.parametrize("p0", [1e-310, 5e-324, P0_RANGE[0] / 2])
def test_a_p0_that_overflows_eq_11_is_refused(queued_only: TestClient, p0: float) -> None:
    cmp_id = queued_only.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
    field, detail = _refused(queued_only, {"type": "learn", "cmp_id": cmp_id, "p0": p0})
    assert field == "p0"
    assert detail.startswith("the initial covariance P_0 must lie in [2.23e-308, 4.49e+307]")
    expand = {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.0]], "p0": p0}
    assert _refused(queued_only, expand)[0] == "p0"
    smallest = {"type": "learn", "cmp_id": cmp_id, "p0": P0_RANGE[0]}
    assert queued_only.post(JOBS, json=smallest).status_code == 202
