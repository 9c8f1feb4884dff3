"""What POST /jobs refuses before a job is queued (server.services.jobs): each refusal's
whole problem body, and no job stored for it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.jobs.runners import NoRunner
from tests.utils import cmp_create_body, demonstration_body

JOBS = "/api/v1/jobs"


@pytest.fixture
def queued_only(api: TestClient) -> Iterator[TestClient]:
    """``api`` with submitted jobs left queued: the refusals run no simulation."""
    state = api.app.state  # type: ignore[attr-defined]
    runner, state.runner = state.runner, NoRunner()
    yield api
    state.runner = runner


def _refused(api: TestClient, body: dict[str, Any], status: int) -> dict[str, Any]:
    response = api.post(JOBS, json=body)
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert api.get(JOBS).json()["count"] == 0  # nothing stored
    problem: dict[str, Any] = response.json()
    return problem


def _invalid(field: str, detail: str) -> dict[str, Any]:
    return {
        "type": "/problems/validation",
        "title": "Unprocessable Content",
        "status": 422,
        "detail": f"{field}: {detail}",
        "instance": JOBS,
        "errors": [
            {
                "field": field,
                "pointer": "/" + field.replace(".", "/"),
                "detail": detail,
                "location": "body",
            }
        ],
    }


def _conflict(detail: str) -> dict[str, Any]:
    return {
        "type": "/problems/conflict",
        "title": "Conflict",
        "status": 409,
        "detail": detail,
        "instance": JOBS,
    }


def test_a_learn_job_needs_the_tp_it_starts_from(queued_only: TestClient) -> None:
    cmp_id = queued_only.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
    current = _refused(queued_only, {"type": "learn", "cmp_id": cmp_id, "init": "current"}, 409)
    assert current == _conflict(
        f"cmp {cmp_id} has no TP to start from: use init 'zero' or 'generalized'"
    )
    body = {"type": "learn", "cmp_id": cmp_id, "init": "generalized"}
    assert _refused(queued_only, body, 409) == _conflict(
        "no learned CMPs of robot 'coman_arm' in query space 'goal_offset' to generalize from"
    )


def test_a_cmp_job_needs_a_movement_it_can_run(queued_only: TestClient) -> None:
    away = cmp_create_body(demonstration=demonstration_body(start_m=(0.2096, -0.1387, -0.2062)))
    cmp_id = queued_only.post("/api/v1/cmps", json=away).json()["id"]
    problem = _refused(queued_only, {"type": "learn", "cmp_id": cmp_id}, 422)
    assert problem["errors"][0]["field"] == "cmp_id"
    assert f"cmp {cmp_id}'s movement starts 50.0 mm from coman_arm's home" in problem["detail"]
    # an evaluate job replays it as it is: no start check
    assert queued_only.post(JOBS, json={"type": "evaluate", "cmp_id": cmp_id}).status_code == 202
    long = cmp_create_body(demonstration=demonstration_body(n_samples=400, duration_s=61.0))
    long_id = queued_only.post("/api/v1/cmps", json=long).json()["id"]
    response = queued_only.post(JOBS, json={"type": "evaluate", "cmp_id": long_id})
    assert response.status_code == 422, response.text
    assert response.json() == _invalid(
        "cmp_id", f"cmp {long_id}'s movement lasts 61 s; a job runs movements of at most 60 s"
    )
    unknown = _refused_unknown(queued_only)
    assert unknown["status"] == 404 and unknown["type"] == "/problems/not-found"


def _refused_unknown(api: TestClient) -> dict[str, Any]:
    response = api.post(JOBS, json={"type": "learn", "cmp_id": 999_999})
    assert response.status_code == 404, response.text
    problem: dict[str, Any] = response.json()
    return problem


@pytest.mark.parametrize(
    ("changes", "field", "detail"),
    [
        (
            {"queries": [[0.1, 0.0], [0.1, 0.0, 0.0]]},
            "queries",
            "all queries need the same dimension",
        ),
        ({"queries": [[0.1]]}, "queries", "an expand query has 2, 3 or 4 values, got 1"),
        ({"queries": [[0.1, 0.0], [3.0, 0.0]]}, "queries.1", "goal offset 3 m is beyond 2 m"),
    ],
)
def test_an_expand_job_needs_queries_it_can_make_movements_of(
    queued_only: TestClient, changes: dict[str, Any], field: str, detail: str
) -> None:
    body = {"type": "expand", "robot": "coman_arm", **changes}
    assert _refused(queued_only, body, 422) == _invalid(field, detail)


def test_an_expand_job_names_an_unknown_robot(queued_only: TestClient) -> None:
    body = {"type": "expand", "robot": "nobody", "queries": [[0.1, 0.0]]}
    problem = _refused(queued_only, body, 422)
    assert problem["errors"][0]["field"] == "robot"
    assert problem["detail"].startswith("robot: unknown robot 'nobody'; known: coman_arm")
