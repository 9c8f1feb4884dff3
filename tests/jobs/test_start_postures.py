"""Jobs start where their movement starts (issue 22): a learn job of a CMP demonstrated 5 cm
from home, and an expand job in the start_goal space, on the embedded runner."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.learning.demos import min_jerk_demo
from server.learning.robots import load_robot
from server.learning.workspace import START_TOLERANCE_M
from tests.jobs.conftest import DURATION_S, finished, wait_for

pytestmark = pytest.mark.slow  # jobs learned from start postures: not in make test-fast


def _first_postures(client: TestClient, job_id: int) -> dict[int, list[np.ndarray]]:
    """Per movement of the job, the first recorded posture of each execution (the viewer
    replays those recorded postures)."""
    url = f"/api/v1/jobs/{job_id}/iterations?limit=200&include=trajectory"
    rows = client.get(url).json()["data"]
    postures: dict[int, list[np.ndarray]] = {}
    for row in rows:
        q = np.array(row["trajectory"]["qpos"][0])
        postures.setdefault(row["query_index"], []).append(q)
    return postures


def test_a_reach_from_5_cm_off_home_is_learned_from_its_start_posture(
    jobs_api: TestClient,
) -> None:
    """The demonstration starts 5 cm from the home end effector (a learn job was refused
    beyond 2 mm): stored with its IK start posture, learned to e_c (1 mm mean), and every
    execution starts at rest there."""
    robot = load_robot("coman_arm")
    start = robot.home_ee_position_m() + np.array([0.0, -0.05, 0.0])
    times, positions = min_jerk_demo(start, start + np.array([0.07, 0.0, 0.07]), DURATION_S, 200.0)
    body = {
        "robot": "coman_arm",
        "name": "from the side",
        "query": [0.07, 0.0],
        "query_space": "goal_offset",
        "demonstration": {"times": times.tolist(), "positions": positions.tolist()},
    }
    created = jobs_api.post("/api/v1/cmps", json=body)
    assert created.status_code == 201, created.text
    cmp = created.json()
    q0 = np.array(cmp["start_qpos"])
    assert np.linalg.norm(robot.ee_position_m(q0) - start) < START_TOLERANCE_M + 1e-4  # y0 fit
    accepted = jobs_api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp["id"]})
    assert accepted.status_code == 202, accepted.text
    job = wait_for(jobs_api, accepted.json()["id"], finished)
    assert job["status"] == "succeeded", job["failure_reason"]
    learned = jobs_api.get(f"/api/v1/cmps/{cmp['id']}").json()
    assert learned["status"] == "learned" and learned["mean_error_m"] < 1e-3  # e_c
    assert learned["start_qpos"] == cmp["start_qpos"]
    (postures,) = _first_postures(jobs_api, job["id"]).values()
    assert len(postures) == job["iterations_done"] >= 2
    for q in postures:
        np.testing.assert_array_equal(q, q0)


def test_an_expand_job_in_start_goal_starts_each_movement_at_its_start(
    jobs_api: TestClient,
) -> None:
    """Three start_goal queries (start x, y, z, goal x, y, z), starting 3-5 cm from home:
    each learned into a CMP of that space whose start posture reaches the query's start,
    and every execution of each starts at rest there."""
    robot = load_robot("coman_arm")
    home = robot.home_ee_position_m()
    starts = [home + np.array(s) for s in ((0.03, 0.0, 0.0), (0.0, -0.05, 0.0), (0.0, 0.0, 0.04))]
    reach = np.array([0.0, 0.08, 0.0])
    queries = [[*s, *(s + reach)] for s in starts]
    body = {"type": "expand", "robot": "coman_arm", "queries": queries}
    accepted = jobs_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    job = wait_for(jobs_api, accepted.json()["id"], finished, timeout_s=180)
    assert job["status"] == "succeeded", job["failure_reason"]
    assert len(job["result_cmp_ids"]) == 3
    postures = _first_postures(jobs_api, job["id"])
    for index, (cmp_id, start) in enumerate(zip(job["result_cmp_ids"], starts, strict=True)):
        cmp = jobs_api.get(f"/api/v1/cmps/{cmp_id}").json()
        assert cmp["query_space"] == "start_goal" and cmp["status"] == "learned"
        assert cmp["mean_error_m"] < 1e-3  # e_c
        q0 = np.array(cmp["start_qpos"])
        assert np.linalg.norm(robot.ee_position_m(q0) - start) < START_TOLERANCE_M + 1e-4
        assert postures[index]
        for q in postures[index]:
            np.testing.assert_array_equal(q, q0)
    generalize = {"robot": "coman_arm", "query_space": "start_goal", "query": queries[1]}
    estimate = jobs_api.post("/api/v1/generalize", json=generalize)
    assert estimate.status_code == 200, estimate.text  # GPR over where movements start, too
