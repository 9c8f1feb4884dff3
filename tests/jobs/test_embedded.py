"""Job lifecycle with the embedded runner: learn, cancel, interrupt + resume, SSE, expand."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api.main import create_app
from tests.jobs.conftest import (
    DURATION_S,
    SLOW_DURATION_S,
    SLOW_JOB,
    finished,
    jobs_settings,
    reach_body,
    wait_for,
)


def _cmp(client: TestClient, offset=(0.14, 0.0, 0.0), name="reach", duration_s=DURATION_S) -> int:
    response = client.post("/api/v1/cmps", json=reach_body(offset, name, duration_s))
    assert response.status_code == 201, response.text
    return response.json()["id"]


def _events(client: TestClient, job_id: int, last_event_id: str | None = None) -> list[dict]:
    headers = {"Last-Event-ID": last_event_id} if last_event_id else {}
    events, current = [], {}
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events", headers=headers) as response:
        assert response.headers["content-type"].startswith("text/event-stream")
        for line in response.iter_lines():
            if not line:
                events.append(current)
                current = {}
                continue
            key, _, value = line.partition(": ")
            current[key] = json.loads(value) if key == "data" else value
    return events


def test_learn_job_lifecycle_and_sse(jobs_api: TestClient) -> None:
    cmp_id = _cmp(jobs_api)
    accepted = jobs_api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id})
    assert accepted.status_code == 202 and accepted.json()["status"] == "queued"
    job = wait_for(jobs_api, accepted.json()["id"], finished)
    assert job["status"] == "succeeded", job["failure_reason"]
    assert job["iterations_done"] == len(job["e_p"]) >= 2
    assert job["e_p"][-1] < job["e_p"][0]
    assert job["result_cmp_ids"] == [cmp_id]
    cmp = jobs_api.get(f"/api/v1/cmps/{cmp_id}").json()
    assert cmp["status"] == "learned" and cmp["provenance"] == "zero"
    assert cmp["tp"] is not None and cmp["mean_error_m"] < 1e-3  # e_c: 1 mm mean
    # A finished job's stream replays its history in order, then ends.
    events = _events(jobs_api, job["id"])
    kinds = [(e["event"], e["data"].get("status", e["data"].get("iteration"))) for e in events]
    n = job["iterations_done"]
    assert kinds == [("status", "queued"), ("status", "running")] + [
        ("iteration", i) for i in range(n)
    ] + [("status", "succeeded")]
    # Resume after the second iteration event: the rest, exactly once.
    resumed = _events(jobs_api, job["id"], last_event_id=events[3]["id"])
    assert [e["data"].get("iteration") for e in resumed[:-1]] == list(range(2, n))
    assert resumed[-1]["data"] == {"status": "succeeded"}
    page = jobs_api.get(f"/api/v1/jobs/{job['id']}/iterations?limit=2").json()
    assert page["count"] == n and len(page["data"]) == 2
    assert page["data"][0]["trajectory"] is None  # left out unless asked for
    url = f"/api/v1/jobs/{job['id']}/iterations?limit=2&include=trajectory"
    assert len(jobs_api.get(url).json()["data"][0]["trajectory"]["positions_m"]) > 10


def test_cancel_takes_effect_within_one_iteration(jobs_api: TestClient) -> None:
    cmp_id = _cmp(jobs_api, duration_s=SLOW_DURATION_S)
    body = {"type": "learn", "cmp_id": cmp_id, **SLOW_JOB}
    job_id = jobs_api.post("/api/v1/jobs", json=body).json()["id"]
    wait_for(jobs_api, job_id, lambda j: j["iterations_done"] >= 1)
    assert jobs_api.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 202
    at_cancel = jobs_api.get(f"/api/v1/jobs/{job_id}").json()["iterations_done"]
    job = wait_for(jobs_api, job_id, finished)
    assert job["status"] == "cancelled", job
    assert job["iterations_done"] <= at_cancel + 1
    assert jobs_api.get(f"/api/v1/cmps/{cmp_id}").json()["status"] == "untrained"
    assert jobs_api.post(f"/api/v1/jobs/{job_id}/cancel").status_code == 409


@pytest.mark.slow  # a restart mid-job: not in make test-fast
def test_restart_interrupts_and_resume_continues_from_the_persisted_tp(tmp_path) -> None:
    settings = jobs_settings(tmp_path)
    with TestClient(create_app(settings)) as client:
        cmp_id = _cmp(client, duration_s=SLOW_DURATION_S)
        body = {"type": "learn", "cmp_id": cmp_id, **SLOW_JOB}
        job_id = client.post("/api/v1/jobs", json=body).json()["id"]
        wait_for(client, job_id, lambda j: j["iterations_done"] >= 2)
    # The service stopped mid-job (its worker processes were terminated).
    with TestClient(create_app(settings)) as client:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        assert job["status"] == "interrupted", job
        before = client.get(f"/api/v1/jobs/{job_id}/iterations?limit=200").json()["data"]
        assert client.post(f"/api/v1/jobs/{job_id}/resume").status_code == 202
        job = wait_for(client, job_id, finished)
        url = f"/api/v1/jobs/{job_id}/iterations?limit=200&include=trajectory"
        after = client.get(url).json()["data"]
    # e_c = 1 nm is out of reach: the job ends by its limits, never by converging.
    assert job["status"] == "failed", job["failure_reason"]
    assert len(before) < len(after) <= 40  # executions before the restart count too
    resumed = after[len(before)]
    # Nothing learned is lost: the first resumed execution runs the last persisted TP.
    np.testing.assert_array_equal(resumed["trajectory"]["tp_executed_w"], before[-1]["tp_w"])
    assert [row["iteration"] for row in after] == list(range(len(after)))


@pytest.mark.slow  # three jobs learned: not in make test-fast
def test_two_jobs_at_once_and_an_expand_job(jobs_api: TestClient) -> None:
    first = _cmp(jobs_api, (0.14, 0.0, 0.0), "a")
    second = _cmp(jobs_api, (0.0, 0.14, 0.0), "b")
    ids = [
        jobs_api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": c}).json()["id"]
        for c in (first, second)
    ]
    jobs = [wait_for(jobs_api, job_id, finished) for job_id in ids]
    assert [j["status"] for j in jobs] == ["succeeded", "succeeded"]
    expand = {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.1], [-0.1, 0.1]]}
    job_id = jobs_api.post("/api/v1/jobs", json=expand).json()["id"]
    job = wait_for(jobs_api, job_id, finished)
    assert job["status"] == "succeeded", job["failure_reason"]
    assert len(job["result_cmp_ids"]) == 2
    added = [jobs_api.get(f"/api/v1/cmps/{i}").json() for i in job["result_cmp_ids"]]
    assert all(c["status"] == "learned" for c in added)
    # Both start from the GPR over what the database already holds.
    assert {c["provenance"] for c in added} <= {"generalized", "learned_from_generalized"}


def test_bad_job_requests_change_nothing(jobs_api: TestClient) -> None:
    assert jobs_api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": 999}).status_code == 404
    bad = {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.1, 0.2, 0.3, 0.4]]}
    response = jobs_api.post("/api/v1/jobs", json=bad)
    assert response.status_code == 422 and "queries" in response.text
    cmp_id = _cmp(jobs_api)
    response = jobs_api.post(
        "/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id, "init": "generalized"}
    )
    assert response.status_code == 409  # nothing learned yet to generalize from
    assert jobs_api.get("/api/v1/jobs").json()["count"] == 0
