"""What POST /jobs refuses before a job is queued (server.services.jobs): each refusal's
whole problem body, and no job stored for it."""

from __future__ import annotations

import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.models import Provenance
from db.repository.cmps import create_cmp
from db.repository.robots import ensure_robot
from server.jobs.runners import NoRunner
from server.learning.cmp import Cmp
from server.learning.demos import reach_dmp
from server.learning.robots import load_robot
from server.learning.workspace import check_movement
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


def _stored_unreachable(database: Database) -> tuple[int, int]:
    """A CMP whose path coman_arm cannot follow (50 cm forward, beyond the stretched arm),
    stored past POST /cmps (which refuses it) as a CMP from before start postures; with the
    sample its path check fails at."""
    robot = load_robot("coman_arm")
    dmp = reach_dmp(robot, np.array([0.5, 0.0, 0.0]))
    with database.transaction() as session:
        ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=robot.joint_names)
        record = create_cmp(
            session,
            robot=robot.name,
            name="too far",
            cmp=Cmp(dmp=dmp, tp=None, c=np.array([0.5, 0.0])),
            query_space="goal_offset",
            provenance=Provenance.ZERO,
        )
        cmp_id = record.id
    failure = check_movement(robot, dmp).failure
    assert failure is not None
    return cmp_id, failure.index


@pytest.mark.slow  # jobs learned: not in make test-fast
def test_a_cmp_job_needs_a_movement_it_can_run(queued_only: TestClient, database: Database) -> None:
    cmp_id, index = _stored_unreachable(database)
    for kind in ("learn", "evaluate"):
        problem = _refused(queued_only, {"type": kind, "cmp_id": cmp_id}, 422)
        assert problem["errors"][0]["field"] == "cmp_id"
        assert problem["detail"].startswith(
            f"cmp_id: coman_arm cannot run cmp {cmp_id}'s movement from its start posture: "
            f"sample {index} (t = {index * 1e-3:.3f} s) at ("
        )
        assert "singular posture" in problem["detail"]  # why: the arm is stretched there
    # 2 cm from home was refused by the start-gap rule; it now starts at its IK posture
    away = cmp_create_body(demonstration=demonstration_body(start_m=(0.1796, -0.1387, -0.2062)))
    away_id = queued_only.post("/api/v1/cmps", json=away).json()["id"]
    assert queued_only.post(JOBS, json={"type": "learn", "cmp_id": away_id}).status_code == 202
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
        ({"queries": [[0.1]]}, "queries", "an expand query has 2, 3, 4 or 6 values, got 1"),
        ({"queries": [[0.1, 0.0], [3.0, 0.0]]}, "queries.1", "goal offset 3 m is beyond 2 m"),
    ],
)
def test_an_expand_job_needs_queries_it_can_make_movements_of(
    queued_only: TestClient, changes: dict[str, Any], field: str, detail: str
) -> None:
    body = {"type": "expand", "robot": "coman_arm", **changes}
    assert _refused(queued_only, body, 422) == _invalid(field, detail)


def test_a_start_goal_expand_job_needs_starts_and_paths_the_arm_can_reach(
    queued_only: TestClient,
) -> None:
    """start_goal queries (start x, y, z, goal x, y, z): a start the arm cannot reach is
    refused naming the query and sample 0; a path it cannot follow, the first sample that
    fails; a start 5 cm from home and a goal 10 cm on are accepted."""
    home = load_robot("coman_arm").home_ee_position_m()
    start = home + np.array([0.0, -0.05, 0.0])
    fine = [*start, *(start + np.array([0.1, 0.0, 0.0]))]
    far_start = [*(home + np.array([1.0, 0.0, 0.0])), *home]  # 1 m forward: beyond the arm
    far_goal = [*start, *(start + np.array([0.5, 0.0, 0.0]))]  # out of the workspace on the way
    for query, pattern in (
        (far_start, r"movement: sample 0 "),
        (far_goal, r"movement: sample [1-9]\d* "),
    ):
        body = {"type": "expand", "robot": "coman_arm", "queries": [fine, query]}
        problem = _refused(queued_only, body, 422)
        assert problem["errors"][0]["field"] == "queries.1"
        assert re.search(f"coman_arm cannot run this {pattern}", problem["detail"]), problem
    body = {"type": "expand", "robot": "coman_arm", "queries": [fine]}
    assert queued_only.post(JOBS, json=body).status_code == 202


def test_an_expand_job_names_an_unknown_robot(queued_only: TestClient) -> None:
    body = {"type": "expand", "robot": "nobody", "queries": [[0.1, 0.0]]}
    problem = _refused(queued_only, body, 422)
    assert problem["errors"][0]["field"] == "robot"
    assert problem["detail"].startswith("robot: unknown robot 'nobody'; known: coman_arm")
