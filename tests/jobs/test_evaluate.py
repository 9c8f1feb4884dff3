"""Evaluate jobs (one fixed-TP replay of a stored CMP) and the learning settings a job takes
and stores with the CMP it learns."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.learning.params import learning_params
from server.learning.robots import load_robot
from tests.jobs.conftest import finished, reach_body, wait_for

pytestmark = pytest.mark.slow  # learn and evaluate jobs: not in make test-fast


def _learned_cmp(client: TestClient, **job) -> tuple[int, dict]:
    created = client.post("/api/v1/cmps", json=reach_body((0.0, 0.1, 0.0), "eval"))
    assert created.status_code == 201, created.text
    cmp_id = created.json()["id"]
    accepted = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id, **job})
    assert accepted.status_code == 202, accepted.text
    done = wait_for(client, accepted.json()["id"], finished)
    assert done["status"] == "succeeded", done["failure_reason"]
    return cmp_id, client.get(f"/api/v1/cmps/{cmp_id}").json()


def _evaluate(client: TestClient, cmp_id: int, **extra) -> dict:
    accepted = client.post("/api/v1/jobs", json={"type": "evaluate", "cmp_id": cmp_id, **extra})
    assert accepted.status_code == 202, accepted.text
    job = wait_for(client, accepted.json()["id"], finished)
    assert job["status"] == "succeeded", job["failure_reason"]
    return job


def test_a_stored_tp_reproduces_its_stored_e_p(jobs_api: TestClient) -> None:
    cmp_id, cmp = _learned_cmp(jobs_api)
    n_steps = 500  # a 0.5 s reach at coman_arm's 1 ms step
    e_c = 1e-3 * n_steps  # the default: 1 mm mean error per step
    for engine in ("exact", "reference"):
        job = _evaluate(jobs_api, cmp_id, engine=engine)
        assert job["iterations_done"] == 1 and job["result_cmp_ids"] == [cmp_id]
        assert abs(job["e_p"][0] - cmp["e_p"]) <= 0.05 * cmp["e_p"], engine
        assert job["e_p"][0] < e_c
        iterations = jobs_api.get(f"/api/v1/jobs/{job['id']}/iterations?include=trajectory")
        (row,) = iterations.json()["data"]
        assert row["trajectory"]["learned"] is False and row["trajectory"]["converged"]
        assert row["mean_error_m"] < 1e-3 and row["max_error_m"] >= row["mean_error_m"]
        assert len(row["trajectory"]["positions_m"]) > 10  # the path, decimated
    heavy = _evaluate(jobs_api, cmp_id, payload_kg=1.0)  # the TP never saw this payload
    assert heavy["e_p"][0] > 2.0 * cmp["e_p"]


def test_learning_settings_are_taken_and_stored(jobs_api: TestClient) -> None:
    robot = load_robot("coman_arm")
    _, cmp = _learned_cmp(jobs_api, preset="paper", alpha_t=120.0, p0=0.5)
    gains = cmp["gains"]
    paper = learning_params(robot, preset="paper")
    assert gains["engine"] == "exact"
    assert gains["learning_alpha_t"] == 120.0 and gains["learning_p0"] == 0.5
    assert gains["learning_beta_t"] == pytest.approx(0.5 * 120.0)  # beta_t / alpha_t = 0.5 s
    assert gains["learning_lambda"] == paper.lam == 0.995
    assert gains["kp_n_per_m"] == robot.gains["low"].kp_n_per_m
    assert "learning_in_contact" not in gains  # learned as the paper does: on every step
    assert "learning_gain_floor" not in gains  # and with eq. 10-11 as written


def test_learning_only_in_free_space_is_recorded(jobs_api: TestClient) -> None:
    """The opt-in ``learn_in_contact: false`` is kept with the job and the TP it made."""
    created = jobs_api.post("/api/v1/cmps", json=reach_body((0.0, 0.1, 0.0), "free space"))
    body = {"type": "learn", "cmp_id": created.json()["id"], "learn_in_contact": False}
    accepted = jobs_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    done = wait_for(jobs_api, accepted.json()["id"], finished)
    assert done["status"] == "succeeded", done["failure_reason"]
    assert done["params"]["learn_in_contact"] is False
    cmp = jobs_api.get(f"/api/v1/cmps/{created.json()['id']}").json()
    assert cmp["gains"]["learning_in_contact"] == 0


def test_the_gain_floor_is_recorded(jobs_api: TestClient) -> None:
    """The opt-in ``gain_floor: true`` is kept with the job and marks the TP it made."""
    created = jobs_api.post("/api/v1/cmps", json=reach_body((0.0, 0.0, 0.05), "gain floor"))
    body = {"type": "learn", "cmp_id": created.json()["id"], "gain_floor": True}
    accepted = jobs_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    done = wait_for(jobs_api, accepted.json()["id"], finished)
    assert done["status"] == "succeeded", done["failure_reason"]
    assert done["params"]["gain_floor"] is True
    cmp = jobs_api.get(f"/api/v1/cmps/{created.json()['id']}").json()
    assert cmp["gains"]["learning_gain_floor"] == 1


@pytest.mark.parametrize(
    ("field", "value"),
    [("lambda", 1.5), ("p0", 0.0), ("alpha_t", -1.0), ("preset", "fast"), ("learn_in_contact", 0)],
)
def test_bad_learning_settings_are_refused(jobs_api: TestClient, field: str, value) -> None:
    created = jobs_api.post("/api/v1/cmps", json=reach_body((0.1, 0.0, 0.0), "bad"))
    body = {"type": "learn", "cmp_id": created.json()["id"], field: value}
    response = jobs_api.post("/api/v1/jobs", json=body)
    assert response.status_code == 422
    assert any(error["field"] == field for error in response.json()["errors"])
