"""What a CMP may store beyond its arrays: metadata a reader can parse back, a payload jobs
can run, and queries of a named space's shape. Each refusal is a 422 naming the field, with
nothing stored; and the errors of a request name fields of *its* body."""

from __future__ import annotations

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.repository.cmps import METADATA_MAX_DEPTH
from server.learning.robots import load_robot
from server.learning.workspace import START_TOLERANCE_M
from tests.utils import cmp_create_body, demonstration_body, table_snapshot

CMPS = "/api/v1/cmps"
JOBS = "/api/v1/jobs"


def _nested(levels: int) -> object:
    value: object = 1
    for _ in range(levels - 1):
        value = [value]
    return {"a": value}  # the object itself is one more level


def _refused(response, field: str) -> str:
    assert response.status_code == 422, response.text
    (error,) = response.json()["errors"]
    assert error["field"] == field
    return str(error["detail"])


def test_metadata_deeper_than_the_bound_is_refused_and_not_stored(
    api: TestClient, database: Database
) -> None:
    """256 levels were stored, then every list page that held the row was a 500 (pydantic's
    serializer stops at 255; the client's parser near 200)."""
    before = table_snapshot(database.engine)
    for levels in (METADATA_MAX_DEPTH + 1, 300):
        body = cmp_create_body(metadata=_nested(levels))
        assert "nested deeper" in _refused(api.post(CMPS, json=body), "metadata")
    assert table_snapshot(database.engine) == before
    stored = api.post(CMPS, json=cmp_create_body(metadata=_nested(METADATA_MAX_DEPTH)))
    assert stored.status_code == 201, stored.text
    assert api.get(CMPS).status_code == 200  # the page with it reads back
    patched = api.patch(
        f"{CMPS}/{stored.json()['id']}", json={"metadata": _nested(300), "version": 1}
    )
    _refused(patched, "metadata")
    assert api.get(f"{CMPS}/{stored.json()['id']}").json()["version"] == 1


@pytest.mark.parametrize("payload", ["heavy", -5.0, 1e9, True])
def test_a_payload_in_metadata_must_be_one_jobs_can_run(
    api: TestClient, database: Database, payload
) -> None:
    before = table_snapshot(database.engine)
    body = cmp_create_body(metadata={"payload_kg": payload})
    detail = _refused(api.post(CMPS, json=body), "metadata.payload_kg")
    assert "payload" in detail
    assert table_snapshot(database.engine) == before


@pytest.mark.parametrize(
    ("space", "query", "detail"),
    [
        ("goal_duration_payload", [0.1, 0.0], "has 4 (dx_m, dy_m, duration_s, payload_kg)"),
        ("goal_duration_payload", [0.1, 0.0, 1.0, 0.5, 2.0], "got 5"),
        ("goal_offset", [0.1], "2 (dx_m, dy_m) or 3 (dx_m, dy_m, dz_m)"),
        ("goal_duration_payload", [0.1, 0.0, 1.0, 80.0], "payload must lie in [0, 50] kg"),
    ],
)
def test_a_named_space_takes_its_own_shape(
    api: TestClient, database: Database, space: str, query: list, detail: str
) -> None:
    """A 2-D goal_duration_payload query used to be stored, and then locked the space to 2-D:
    a right 4-D CMP was refused, and an expand job learned and failed at the store."""
    before = table_snapshot(database.engine)
    body = cmp_create_body(query=tuple(query), query_space=space)
    assert detail in _refused(api.post(CMPS, json=body), "query")
    assert table_snapshot(database.engine) == before
    other = cmp_create_body(query=(0.1, 0.0, 1.0, 0.5), query_space="goal_duration_payload")
    assert api.post(CMPS, json=other).status_code == 201


def test_job_errors_name_fields_of_the_body_and_bad_json_the_body(api: TestClient) -> None:
    """pydantic puts a tagged union's tag in front (expand.queries); malformed JSON gave its
    character offset as the field."""
    bad = api.post(JOBS, json={"type": "expand", "robot": "coman_arm", "queries": "x"})
    assert _refused(bad, "queries")
    assert bad.json()["errors"][0]["pointer"] == "/queries"
    learn = api.post(JOBS, json={"type": "learn", "cmp_id": 1, "max_iterations": 0})
    _refused(learn, "max_iterations")
    broken = api.post(
        JOBS, content=b'{"type": "expand", bad', headers={"content-type": "application/json"}
    )
    assert "not valid JSON" in _refused(broken, "")
    assert broken.json()["errors"][0]["pointer"] == ""


def test_generalize_refuses_absurd_queries_before_looking_for_cmps(api: TestClient) -> None:
    """It was a 409 (nothing to generalize from) on an empty database."""
    answer = api.post("/api/v1/generalize", json={"robot": "coman_arm", "query": [1e300, 0.0]})
    assert "beyond" in _refused(answer, "query")


@pytest.mark.parametrize("path", ["/api/v1/health", CMPS, "/api/v1/robots"])
def test_head_answers_every_get_route_without_a_body(api: TestClient, path: str) -> None:
    got, head = api.get(path), api.head(path)
    assert head.status_code == got.status_code == 200
    assert head.content == b""
    assert head.headers["content-type"] == got.headers["content-type"]
    assert api.head("/api/v1/generalize").status_code == 405  # POST only: still refused


def test_a_movement_that_starts_away_from_home_is_learned_from_there(
    api: TestClient, database: Database
) -> None:
    """Every execution started at home: a demonstration 2 cm away ran 15 executions and
    stopped at 8.6 mm, so its learn job was refused. It now starts at rest at the IK posture
    of its start, stored with the CMP, and the learn job is queued."""
    home = [0.1596, -0.1387, -0.2062]  # coman_arm's, to 0.1 mm
    away = cmp_create_body(demonstration=demonstration_body(start_m=[home[0] + 0.02, *home[1:]]))
    created = api.post(CMPS, json=away).json()
    robot = load_robot("coman_arm")
    start = np.array(created["start_qpos"])
    assert not np.array_equal(start, robot.home_qpos)
    reached = robot.ee_position_m(start) - np.array(created["dmp"]["y0"])
    assert np.linalg.norm(reached) < START_TOLERANCE_M  # 0.1 mm
    queued = api.post(JOBS, json={"type": "learn", "cmp_id": created["id"], "max_iterations": 1})
    assert queued.status_code == 202, queued.text


@pytest.mark.slow  # minute-long plans: not in make test-fast
def test_jobs_refuse_movements_longer_than_a_minute(api: TestClient) -> None:
    """A 1e4 s demonstration was stored and could be learned: about 30 GB and 13 hours of
    simulation (120 s measured at 384 MB and 38 s an execution). Stored yes, run no."""
    long = cmp_create_body(demonstration=demonstration_body(duration_s=100.0, n_samples=300))
    cmp_id = api.post(CMPS, json=long).json()["id"]
    for kind in ("learn", "evaluate"):
        detail = _refused(api.post(JOBS, json={"type": kind, "cmp_id": cmp_id}), "cmp_id")
        assert "lasts 100 s" in detail and "at most 60 s" in detail


@pytest.mark.parametrize(
    ("extra", "field"),
    [
        ({"name": "a\x00b"}, "name"),
        ({"name": "two\nlines"}, "name"),
        ({"metadata": {"note": "x\x00"}}, "metadata"),
        ({"metadata": {"k\x00": 1}}, "metadata"),
    ],
)
def test_nul_is_refused_by_name_on_every_backend(
    api: TestClient, database: Database, extra: dict, field: str
) -> None:
    """On PostgreSQL a NUL in a name was a 500 (text cannot hold it), and an SQLite database
    holding one could not be moved to PostgreSQL."""
    before = table_snapshot(database.engine)
    _refused(api.post(CMPS, json=cmp_create_body(**extra)), field)
    assert table_snapshot(database.engine) == before
    cmp_id = api.post(CMPS, json=cmp_create_body()).json()["id"]
    _refused(api.patch(f"{CMPS}/{cmp_id}", json={**extra, "version": 1}), field)
