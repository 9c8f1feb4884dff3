"""Bad input: 422/404/409/413 as RFC 9457 problems naming the field, and nothing changes."""

from __future__ import annotations

import copy
import json

import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from server.api.main import create_app
from server.settings import Settings
from tests.utils import cmp_create_body, demonstration_body, table_snapshot

CMPS = "/api/v1/cmps"
JOBS = "/api/v1/jobs"


def _problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == "application/problem+json"
    body = response.json()
    assert body["status"] == status and body["title"] and body["detail"]
    return body


def _with(path: str, value) -> dict:
    """A valid create body with the dotted ``path`` set to ``value``."""
    body = copy.deepcopy(cmp_create_body())
    *parents, last = path.split(".")
    target = body
    for key in parents:
        target = target[int(key)] if isinstance(target, list) else target[key]
    if isinstance(target, list):
        target[int(last)] = value
    else:
        target[last] = value
    return body


def _raw_json(body: dict, old: str, new: str) -> bytes:
    """JSON text with ``old`` replaced once: how a client sends NaN/Infinity literals."""
    text = json.dumps(body)
    assert old in text
    return text.replace(old, new, 1).encode()


_DEMO = cmp_create_body()["demonstration"]
BAD_CREATES = {
    "nan position": (
        _raw_json(_with("demonstration.positions.5.1", 123.5), "123.5", "NaN"),
        "demonstration.positions.5.1",
    ),
    "inf time": (
        _raw_json(_with("demonstration.times.3", 123.5), "123.5", "Infinity"),
        "demonstration.times.3",
    ),
    "nan query": (_raw_json(_with("query.0", 123.5), "123.5", "NaN"), "query.0"),
    "position of 2 coordinates": (
        _with("demonstration.positions.4", [0.1, 0.2]),
        "demonstration.positions.4",
    ),
    "times and positions differ in length": (
        _with("demonstration.times", _DEMO["times"][:-1]),
        "demonstration.positions",
    ),
    "non-increasing times": (_with("demonstration.times.7", 0.0), "demonstration.times"),
    "fewer samples than bases": (
        _with("n_basis", len(_DEMO["times"]) + 1),
        "demonstration.positions",
    ),
    "unknown robot": (_with("robot", "no_such_robot"), "robot"),
    "empty query": (_with("query", []), "query"),
    "bad query space": (_with("query_space", "Goal Offset!"), "query_space"),
    "unknown field": (_with("colour", "red"), "colour"),
    "nan in metadata": (_raw_json(_with("metadata", {"x": 123.5}), "123.5", "NaN"), "metadata"),
    # Found by the fuzz test (test_fuzz.py) or while writing it:
    "two samples": (  # was a 500: numpy.gradient's ValueError
        _with("demonstration", demonstration_body(n_samples=2)) | {"n_basis": 2},
        "demonstration.times",
    ),
    "number as a string": (_with("n_basis", "20"), "n_basis"),  # was read as 20
    "boolean as a number": (
        _with("demonstration.positions.3.0", True),
        "demonstration.positions.3.0",
    ),
}


@pytest.mark.parametrize("case", list(BAD_CREATES))
def test_bad_create_names_the_field_and_changes_nothing(
    api: TestClient, database: Database, case: str
) -> None:
    api.post(CMPS, json=cmp_create_body(name="existing")).raise_for_status()
    before = table_snapshot(database.engine)
    body, field = BAD_CREATES[case]
    if isinstance(body, bytes):
        response = api.post(CMPS, content=body, headers={"content-type": "application/json"})
    else:
        response = api.post(CMPS, json=body)
    problem = _problem(response, 422)
    assert field in [error["field"] for error in problem["errors"]], problem
    assert problem["errors"][0]["pointer"].startswith("/")
    assert table_snapshot(database.engine) == before


def test_failed_writes_leave_the_database_exactly_as_it_was(
    api: TestClient, database: Database
) -> None:
    cmp = api.post(CMPS, json=cmp_create_body()).json()
    api.patch(f"{CMPS}/{cmp['id']}", json={"name": "v2", "version": 1}).raise_for_status()
    export = api.get(f"{CMPS}/{cmp['id']}/export").json()
    before = table_snapshot(database.engine)
    url = f"{CMPS}/{cmp['id']}"
    _problem(api.patch(url, json={"name": "stale", "version": 1}), 409)
    _problem(api.patch(url, json={"name": "", "version": 2}), 422)
    nan_meta = _raw_json({"metadata": {"a": 1.5}, "version": 2}, "1.5", "NaN")
    _problem(api.patch(url, content=nan_meta, headers={"content-type": "application/json"}), 422)
    _problem(api.patch(f"{CMPS}/424242", json={"name": "x", "version": 1}), 404)
    _problem(api.delete(url, params={"version": 1}), 409)
    _problem(api.post(f"{CMPS}/import", json={**export, "schema_version": 2}), 422)
    _problem(api.post(f"{CMPS}/import", json={**export, "query": [1.0, 2.0, 3.0]}), 422)
    wrong_dmp = {**export, "dmp": {**export["dmp"], "y0": [0.0, 0.0]}}
    assert _problem(api.post(f"{CMPS}/import", json=wrong_dmp), 422)["errors"][0]["field"] == (
        "dmp.y0"
    )
    assert table_snapshot(database.engine) == before


def test_unknown_ids_and_robots_are_404(api: TestClient) -> None:
    for path in (f"{CMPS}/31337", f"{CMPS}/31337/export", "/api/v1/robots/no_such_robot"):
        _problem(api.get(path), 404)
    _problem(api.get(CMPS, params={"robot": "no_such_robot"}), 422)
    _problem(api.get(f"{CMPS}/not-an-int"), 422)


def test_bodies_above_the_limit_are_413_declared_or_streamed(tmp_path) -> None:
    limit = 2_000
    url = f"sqlite:///{tmp_path / 'limit.sqlite3'}"
    settings = Settings(database_url=url, viewer_port=0, max_body_bytes=limit)
    body = json.dumps(cmp_create_body()).encode()
    assert len(body) > limit
    with TestClient(create_app(settings)) as client:
        declared = client.post(CMPS, content=body, headers={"content-type": "application/json"})
        assert str(limit) in _problem(declared, 413)["detail"]

        def chunks():  # no Content-Length: the middleware has to count what arrives
            for start in range(0, len(body), 500):
                yield body[start : start + 500]

        streamed = client.post(CMPS, content=chunks(), headers={"content-type": "application/json"})
        _problem(streamed, 413)
        assert client.get(CMPS).json()["count"] == 0
        small = json.dumps({"name": "x", "version": 1}).encode()
        assert len(small) < limit
        headers = {"content-type": "application/json"}
        _problem(client.patch(f"{CMPS}/1", content=small, headers=headers), 404)  # parsed


def test_json_numbers_are_read_as_json_has_them(api: TestClient, database: Database) -> None:
    # 20.0 is the integer 20 to JSON and JSON Schema; false and "0.5" are not numbers (they
    # were stored as 0.0 and 0.5).
    created = api.post(CMPS, json=cmp_create_body(n_basis=20.0))
    assert created.status_code == 201, created.text
    assert len(created.json()["dmp"]["w"][0]) == 20
    before = table_snapshot(database.engine)
    expand = {"type": "expand", "robot": "coman_arm", "queries": [[0.14, 0.0]]}
    for key, value in [("beta_t", False), ("alpha_t", "0.5"), ("max_iterations", True)]:
        problem = _problem(api.post(JOBS, json={**expand, key: value}), 422)
        assert problem["errors"][0]["field"].endswith(key), problem
    assert table_snapshot(database.engine) == before


def test_openapi_documents_every_problem_as_sent(api: TestClient) -> None:
    spec = api.get("/api/v1/openapi.json").json()
    problem = {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
    for path, item in spec["paths"].items():
        for method, operation in item.items():
            responses = operation["responses"]
            # FastAPI documents its own 422 body (HTTPValidationError) as application/json.
            assert responses.get("422", {"content": problem})["content"] == problem, path
            if "requestBody" in operation:  # a body that is not UTF-8 is FastAPI's 400
                assert responses["400"]["content"] == problem, (method, path)
    assert "HTTPValidationError" not in spec["components"]["schemas"]
    not_utf8 = api.post(
        CMPS, content=b'{"name": "\xff"}', headers={"content-type": "application/json"}
    )
    _problem(not_utf8, 400)


@pytest.mark.parametrize(
    ("method", "path", "allow"),
    [
        ("OPTIONS", CMPS, "GET, POST"),  # Allow named only POST, the first route's
        ("PUT", f"{CMPS}/1", "DELETE, GET, PATCH"),
        ("POST", "/api/v1/health", "GET"),
    ],
)
def test_405_allows_every_method_of_the_path(
    api: TestClient, method: str, path: str, allow: str
) -> None:
    response = api.request(method, path)
    _problem(response, 405)
    assert response.headers["allow"] == allow


def test_a_crash_names_its_request_and_promises_nothing_it_cannot(
    tmp_path, monkeypatch, caplog
) -> None:
    """An unexpected error is a 500 whose detail, header and log line carry the request id
    (the log line had ``req=-``: Starlette runs the handler outside the middleware). Only a
    read says it changed nothing: a write may have committed before the error."""
    from server.api.routes import cmps as routes

    def broken(*_args, **_kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(routes, "cmp_public", broken)
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'c.sqlite3'}", viewer_port=0))
    with TestClient(app, raise_server_exceptions=False) as client:
        created = client.post(CMPS, json=cmp_create_body(), headers={"X-Request-ID": "req-w1"})
        read = client.get(f"{CMPS}/1", headers={"X-Request-ID": "req-r1"})
    write = _problem(created, 500)
    assert created.headers["x-request-id"] == "req-w1" and "req-w1" in write["detail"]
    assert "may have been stored" in write["detail"]
    assert "changed nothing" in _problem(read, 500)["detail"]
    crashes = [r for r in caplog.records if r.getMessage().startswith("unhandled error")]
    assert [getattr(r, "request_id", None) for r in crashes] == ["req-w1", "req-r1"]


def test_a_lost_database_is_a_503_not_a_500(tmp_path, monkeypatch) -> None:
    """PostgreSQL stopped under a running API: every request was a 500 /problems/internal."""
    from sqlalchemy.exc import OperationalError

    from server.api.routes import cmps as routes

    def down(*_args, **_kwargs):
        raise OperationalError("INSERT ...", {}, ConnectionRefusedError("127.0.0.1:5432"))

    monkeypatch.setattr(routes.repo, "create_cmp", down)
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'd.sqlite3'}", viewer_port=0))
    with TestClient(app, raise_server_exceptions=False) as client:
        answer = client.post(CMPS, json=cmp_create_body())
    body = _problem(answer, 503)
    assert body["type"] == "/problems/unavailable" and answer.headers["retry-after"] == "5"
    assert "5432" not in body["detail"]  # the driver's text stays in the log


def test_after_a_500_the_connection_serves_the_next_request(tmp_path, monkeypatch) -> None:
    """Starlette's last-resort handler re-raised after answering: uvicorn logged a second
    traceback and closed the keep-alive connection, so the client's next call failed with
    'Connection reset by peer'."""
    import httpx

    from server.api.routes import cmps as routes
    from tests.utils import serving_in_thread

    def broken(*_args, **_kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(routes, "cmp_public", broken)
    url = f"sqlite:///{tmp_path / 'k.sqlite3'}"
    app = create_app(Settings(database_url=url, viewer_port=0, job_runner="none"))
    with serving_in_thread(app) as root, httpx.Client(base_url=root, timeout=30) as client:
        assert client.post(CMPS, json=cmp_create_body()).status_code == 500
        assert client.get("/api/v1/health").status_code == 200  # the same connection
        assert client.get("/api/v1/robots").status_code == 200
