"""A CMP and the jobs on it: the payload its query names is the one jobs run, a CMP a job
still needs cannot be deleted, and where a learned TP came from stays true."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.jobs.conftest import SLOW_DURATION_S, SLOW_JOB, finished, reach_body, wait_for

CMPS, JOBS = "/api/v1/cmps", "/api/v1/jobs"


def _job(client: TestClient, **body) -> int:
    accepted = client.post(JOBS, json=body)
    assert accepted.status_code == 202, accepted.text
    return int(accepted.json()["id"])


def _payload_cmp(client: TestClient, payload_kg: float, name: str) -> int:
    body = reach_body((0.0, 0.1, 0.0), name)
    body["query_space"], body["query"] = "goal_duration_payload", [0.0, 0.1, 0.5, payload_kg]
    created = client.post(CMPS, json=body)
    assert created.status_code == 201, created.text
    return int(created.json()["id"])


@pytest.mark.slow  # jobs learned: not in make test-fast
def test_jobs_run_the_payload_the_query_names(jobs_api: TestClient) -> None:
    """A goal_duration_payload CMP of 1.5 kg was evaluated (and learned) at 0 kg: its zero-TP
    e_p equalled the 0 kg CMP's (16.30 for both, measured by a new user)."""
    light, heavy = _payload_cmp(jobs_api, 0.0, "light"), _payload_cmp(jobs_api, 1.5, "heavy")
    e_p = {}
    for cmp_id in (light, heavy):
        job = wait_for(jobs_api, _job(jobs_api, type="evaluate", cmp_id=cmp_id), finished)
        assert job["status"] == "succeeded", job["failure_reason"]
        e_p[cmp_id] = job["e_p"][0]
    assert e_p[heavy] > 1.5 * e_p[light]  # the arm sags under 1.5 kg it was not told of
    learned = wait_for(jobs_api, _job(jobs_api, type="learn", cmp_id=heavy), finished)
    assert learned["status"] == "succeeded", learned["failure_reason"]
    # its TP holds the 1.5 kg: replayed at 0 kg (the request's payload) it tracks worse
    at_zero = wait_for(
        jobs_api, _job(jobs_api, type="evaluate", cmp_id=heavy, payload_kg=0.0), finished
    )
    stored = jobs_api.get(f"{CMPS}/{heavy}").json()
    assert at_zero["e_p"][0] > 2.0 * stored["e_p"]


def test_a_cmp_in_use_by_an_unfinished_job_is_not_deleted(jobs_api: TestClient) -> None:
    """DELETE was a 204 mid-job; the job then failed with 'internal error:
    RecordNotFoundError'."""
    created = jobs_api.post(CMPS, json=reach_body((0.1, 0.0, 0.0), duration_s=SLOW_DURATION_S))
    cmp_id = created.json()["id"]
    job_id = _job(jobs_api, type="learn", cmp_id=cmp_id, **SLOW_JOB)
    refused = jobs_api.delete(f"{CMPS}/{cmp_id}")
    assert refused.status_code == 409, refused.text
    assert f"job(s) {job_id}" in refused.json()["detail"]
    assert jobs_api.get(f"{CMPS}/{cmp_id}").status_code == 200
    assert jobs_api.post(f"{JOBS}/{job_id}/cancel").status_code == 202
    assert wait_for(jobs_api, job_id, finished)["status"] == "cancelled"
    assert jobs_api.delete(f"{CMPS}/{cmp_id}").status_code == 204  # nothing needs it now


@pytest.mark.slow  # jobs learned: not in make test-fast
def test_init_current_needs_a_tp_and_keeps_provenance_true(jobs_api: TestClient) -> None:
    untrained = jobs_api.post(CMPS, json=reach_body((0.1, 0.0, 0.0), "untrained")).json()
    refused = jobs_api.post(
        JOBS, json={"type": "learn", "cmp_id": untrained["id"], "init": "current"}
    )
    assert refused.status_code == 409 and "no TP" in refused.json()["detail"]
    # a generalized CMP (persisted estimate), learned on from its TP
    for offset in ((0.1, 0.0, 0.0), (0.0, 0.1, 0.0)):
        cmp_id = jobs_api.post(CMPS, json=reach_body(offset, "seed")).json()["id"]
        job = wait_for(jobs_api, _job(jobs_api, type="learn", cmp_id=cmp_id), finished)
        assert job["status"] == "succeeded", job["failure_reason"]
    # far from both examples the estimate is poor (about their mean), so learning must run
    answer = jobs_api.post(
        "/api/v1/generalize",
        json={"robot": "coman_arm", "query": [-0.1, -0.05], "persist": True, "name": "est"},
    )
    assert answer.status_code in (200, 201), answer.text
    estimate = answer.json()["id"]
    assert jobs_api.get(f"{CMPS}/{estimate}").json()["provenance"] == "generalized"
    job = wait_for(
        jobs_api, _job(jobs_api, type="learn", cmp_id=estimate, init="current"), finished
    )
    assert job["status"] == "succeeded", job["failure_reason"]
    assert job["iterations_done"] > 1  # learning executions, then the check
    assert jobs_api.get(f"{CMPS}/{estimate}").json()["provenance"] == "learned_from_generalized"
