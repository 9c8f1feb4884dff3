"""Every endpoint that names a robot works as the first request of a fresh database (no
robot rows yet), on SQLite and PostgreSQL: an expand job first of all (issue 12, fix 1)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from server.api.main import create_app
from tests.jobs.conftest import finished, jobs_settings, reach_body, wait_for
from tests.utils import cmp_create_body

pytestmark = pytest.mark.slow  # expand jobs on a fresh database: not in make test-fast

BACKENDS = ["sqlite", "postgresql"]


@pytest.fixture(params=BACKENDS)
def fresh_api(request, fresh_db_url, tmp_path):
    url = fresh_db_url(request.param)  # an empty database: the app upgrades it at start
    with TestClient(create_app(jobs_settings(tmp_path, database_url=url))) as client:
        yield client


def test_expand_job_is_a_fresh_databases_first_request(fresh_api: TestClient) -> None:
    body = {"type": "expand", "robot": "coman_arm", "queries": [[0.1, 0.0], [0.0, 0.1]]}
    accepted = fresh_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    job = wait_for(fresh_api, accepted.json()["id"], finished, timeout_s=120)
    assert job["status"] == "succeeded", job["failure_reason"]
    assert len(job["result_cmp_ids"]) == 2  # one CMP per query
    listed = fresh_api.get("/api/v1/cmps", params={"robot": "coman_arm"}).json()
    assert listed["count"] == 2


@pytest.mark.parametrize(
    ("method", "path", "body", "status"),
    [
        ("get", "/api/v1/robots/coman_arm", None, 200),
        ("get", "/api/v1/cmps?robot=coman_arm", None, 200),
        ("post", "/api/v1/cmps", cmp_create_body(), 201),
        ("post", "/api/v1/generalize", {"robot": "coman_arm", "query": [0.1, 0.0]}, 409),
    ],
)
def test_endpoints_naming_a_robot_answer_from_empty(fresh_api, method, path, body, status):
    response = getattr(fresh_api, method)(path, **({} if body is None else {"json": body}))
    assert response.status_code == status, response.text
    if status >= 400:  # a clear problem that names what is missing, never a 500
        assert "coman_arm" in response.json()["detail"]


def test_import_is_a_fresh_databases_first_request(fresh_api, tmp_path) -> None:
    source = tmp_path / "source"
    source.mkdir()
    with TestClient(create_app(jobs_settings(source))) as other:
        cmp_id = other.post("/api/v1/cmps", json=reach_body((0.1, 0.0, 0.0))).json()["id"]
        exported = other.get(f"/api/v1/cmps/{cmp_id}/export").json()
    response = fresh_api.post("/api/v1/cmps/import", json=exported)
    assert response.status_code == 201, response.text
