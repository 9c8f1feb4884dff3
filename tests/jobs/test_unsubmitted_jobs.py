"""POST /jobs never commits a job that it then answers with a 5xx (issue 28: with a broken
pool every POST /jobs was a 500 that left its job ``queued`` until a restart).

A job the runner does not take is deleted (the client never learnt its id) and answered 503
``/problems/unavailable``; a resume the runner does not take leaves the job ``interrupted``,
with its reason, to be resumed again.
"""

from __future__ import annotations

from fastapi.testclient import TestClient

from db.repository.jobs import claim_job, create_job, get_job, interrupt_running
from server.api.main import create_app
from tests.jobs.conftest import jobs_settings, reach_body


def _assert_unavailable(response) -> None:
    assert response.status_code == 503, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert response.headers["retry-after"] == "5"
    problem = response.json()
    assert problem["type"] == "/problems/unavailable"
    assert "cannot take jobs" in problem["detail"]


def test_a_job_the_runner_cannot_take_is_a_503_and_not_kept(tmp_path) -> None:
    with TestClient(create_app(jobs_settings(tmp_path))) as client:
        cmp_id = client.post("/api/v1/cmps", json=reach_body((0.14, 0.0, 0.0))).json()["id"]
        database = client.app.state.db  # type: ignore[attr-defined]
        with database.transaction() as session:  # a job a dead service left interrupted
            job = create_job(session, type="learn", params={"cmp_id": cmp_id})
            assert claim_job(session, job_id=job.id, worker="embedded:1")
        with database.transaction() as session:
            (interrupted_id,) = interrupt_running(session)
            reason = get_job(session, job_id=interrupted_id).failure_reason
        client.app.state.runner.close()  # type: ignore[attr-defined]  # as at shutdown
        assert client.get("/api/v1/ready").status_code == 503
        _assert_unavailable(client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}))
        expand = {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.1]]}
        _assert_unavailable(client.post("/api/v1/jobs", json=expand))
        _assert_unavailable(client.post(f"/api/v1/jobs/{interrupted_id}/resume"))
        listed = client.get("/api/v1/jobs").json()
        with database.read() as session:
            kept = get_job(session, job_id=interrupted_id)
    assert [job["id"] for job in listed["data"]] == [interrupted_id]  # no queued job left
    assert kept.status == "interrupted" and kept.failure_reason == reason  # resumable again
    assert kept.status_history[-3:] == ["interrupted", "queued", "interrupted"]
