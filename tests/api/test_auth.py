"""API keys and roles: 401/403 on every route, revocation, the audit log, the start rule."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.models import Role
from db.repository.access import revoke_key
from server import access
from server.access import AccessRuleError, check_access, create_key
from server.api.main import create_app
from server.settings import Settings
from tests.utils import cheap_key_hasher, cmp_create_body

#: Least role of every route; None: no key needed. A new route must be added here, or
#: test_every_route_is_classified fails: no route can escape the matrix.
LEAST_ROLE: dict[tuple[str, str], Role | None] = {
    ("GET", "/api/v1/health"): None,
    ("GET", "/api/v1/ready"): None,
    ("GET", "/metrics"): Role.READER,
    ("GET", "/api/v1/robots"): Role.READER,
    ("GET", "/api/v1/robots/{robot}"): Role.READER,
    ("POST", "/api/v1/robots"): Role.ADMIN,
    ("DELETE", "/api/v1/robots/{robot}"): Role.ADMIN,
    ("POST", "/api/v1/cmps/import"): Role.WRITER,
    ("GET", "/api/v1/cmps/{cmp_id}/export"): Role.READER,
    ("POST", "/api/v1/cmps"): Role.WRITER,
    ("GET", "/api/v1/cmps"): Role.READER,
    ("GET", "/api/v1/cmps/{cmp_id}"): Role.READER,
    ("PATCH", "/api/v1/cmps/{cmp_id}"): Role.WRITER,
    ("DELETE", "/api/v1/cmps/{cmp_id}"): Role.ADMIN,
    ("GET", "/api/v1/cmps/{cmp_id}/trajectory"): Role.READER,
    ("POST", "/api/v1/generalize"): Role.READER,  # with "persist": writer (own test)
    ("POST", "/api/v1/jobs"): Role.WRITER,
    ("GET", "/api/v1/jobs"): Role.READER,
    ("GET", "/api/v1/jobs/{job_id}"): Role.READER,
    ("GET", "/api/v1/jobs/{job_id}/iterations"): Role.READER,
    ("POST", "/api/v1/jobs/{job_id}/cancel"): Role.WRITER,
    ("POST", "/api/v1/jobs/{job_id}/resume"): Role.WRITER,
    # a robot client of a hardware job: its key is a writer's
    ("POST", "/api/v1/jobs/{job_id}/claim"): Role.WRITER,
    ("POST", "/api/v1/jobs/{job_id}/executions/next"): Role.WRITER,
    ("POST", "/api/v1/jobs/{job_id}/executions"): Role.WRITER,
    ("GET", "/api/v1/jobs/{job_id}/events"): Role.READER,
    ("GET", "/api/v1/keys"): Role.ADMIN,
    ("POST", "/api/v1/keys"): Role.ADMIN,
    ("DELETE", "/api/v1/keys/{key_id}"): Role.ADMIN,
    ("GET", "/api/v1/audit"): Role.ADMIN,
}
RANK = [Role.READER, Role.WRITER, Role.ADMIN]
#: Path parameters of rows that do not exist: a permitted request gets 404, never 401/403.
PATH_VALUES = {"{robot}": "coman_arm", "{cmp_id}": "999", "{job_id}": "999", "{key_id}": "999"}


@pytest.fixture
def keyed(
    database: Database, db_url: str, monkeypatch
) -> Iterator[tuple[TestClient, dict[Role, str]]]:
    """An app whose database holds one key per role (so keys are required).

    Its keys are argon2 hashes with the cheapest parameters (1 pass, 1 MiB): a verify takes
    well under 1 ms instead of ~0.14 s; test_real_hash_parameters checks the real ones.
    """
    monkeypatch.setattr(access, "_HASHER", cheap_key_hasher())
    keys = {}
    with database.transaction() as session:
        for role in RANK:
            keys[role], _ = create_key(session, name=f"the-{role.value}", role=role, actor="test")
    settings = Settings(database_url=db_url, viewer_port=0, job_runner="none")
    with TestClient(create_app(settings)) as client:
        yield client, keys


def _bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def _path(template: str) -> str:
    for name, value in PATH_VALUES.items():
        template = template.replace(name, value)
    return template


def test_every_route_is_classified() -> None:
    app = create_app(Settings(database_url="sqlite://", viewer_port=0, job_runner="none"))
    operations = {
        (method.upper(), path) for path, item in app.openapi()["paths"].items() for method in item
    }
    # /metrics is served but kept out of the schema (Prometheus text, not JSON)
    assert operations | {("GET", "/metrics")} == set(LEAST_ROLE)


@pytest.mark.parametrize(("method", "template"), sorted(LEAST_ROLE))
def test_route_by_role(keyed, method: str, template: str) -> None:
    client, keys = keyed
    least = LEAST_ROLE[(method, template)]
    path = _path(template)
    kwargs = {"json": {}} if method in {"POST", "PATCH"} else {}
    no_key = client.request(method, path, **kwargs)
    wrong_key = client.request(method, path, headers=_bearer("cmpdb_not-a-key"), **kwargs)
    if least is None:
        assert no_key.status_code not in (401, 403) and wrong_key.status_code not in (401, 403)
        return
    for response in (no_key, wrong_key):
        assert response.status_code == 401
        assert response.headers["content-type"] == "application/problem+json"
        assert response.headers["www-authenticate"].startswith("Bearer")
        assert response.json()["status"] == 401
    for role in RANK:
        response = client.request(method, path, headers=_bearer(keys[role]), **kwargs)
        if RANK.index(role) < RANK.index(least):
            assert response.status_code == 403, (role, response.text)
            problem = response.json()
            assert problem["status"] == 403 and least.value in problem["detail"]
            assert response.headers["content-type"] == "application/problem+json"
        else:
            assert response.status_code not in (401, 403), (role, response.text)


def test_generalize_with_persist_needs_a_writer(keyed) -> None:
    client, keys = keyed
    body = {"robot": "coman_arm", "query": [0.1, 0.0], "persist": True}
    reader = client.post("/api/v1/generalize", json=body, headers=_bearer(keys[Role.READER]))
    assert reader.status_code == 403 and "persist" in reader.json()["detail"]
    writer = client.post("/api/v1/generalize", json=body, headers=_bearer(keys[Role.WRITER]))
    assert writer.status_code == 409  # allowed; no learned CMP to generalize from yet


def test_cookie_reads_but_never_writes(keyed) -> None:
    client, keys = keyed
    client.cookies.set("cmpdb_key", keys[Role.ADMIN])
    try:
        assert client.get("/api/v1/cmps").status_code == 200
        # a cross-site form could send the cookie: writes need the header
        assert client.post("/api/v1/cmps", json=cmp_create_body()).status_code == 401
    finally:
        client.cookies.clear()


def test_revoked_key_stops_working(keyed, database: Database, monkeypatch) -> None:
    client, keys = keyed
    admin = _bearer(keys[Role.ADMIN])
    listed = client.get("/api/v1/keys", headers=admin).json()
    reader_id = next(k["id"] for k in listed["data"] if k["role"] == "reader")
    assert client.get("/api/v1/cmps", headers=_bearer(keys[Role.READER])).status_code == 200
    # through the API: refused at once on this server
    assert client.delete(f"/api/v1/keys/{reader_id}", headers=admin).status_code == 204
    assert client.get("/api/v1/cmps", headers=_bearer(keys[Role.READER])).status_code == 401
    # elsewhere (the CLI, another server): refused once the remembered check expires
    assert client.get("/api/v1/cmps", headers=_bearer(keys[Role.WRITER])).status_code == 200
    with database.transaction() as session:
        revoke_key(session, name_or_id="the-writer", actor="test")
    monkeypatch.setattr(access, "RECHECK_S", 0.0)
    assert client.get("/api/v1/cmps", headers=_bearer(keys[Role.WRITER])).status_code == 401


def test_keys_and_deletes_are_audited(keyed) -> None:
    client, keys = keyed
    admin = _bearer(keys[Role.ADMIN])
    made = client.post("/api/v1/keys", json={"name": "ci-bot", "role": "writer"}, headers=admin)
    assert made.status_code == 201
    new_key = made.json()["key"]
    assert client.get("/api/v1/keys", headers=admin).text.count(new_key) == 0  # shown once
    again = client.post("/api/v1/keys", json={"name": "ci-bot", "role": "reader"}, headers=admin)
    assert again.status_code == 409 and "ci-bot" in again.json()["detail"]
    created = client.post("/api/v1/cmps", json=cmp_create_body(), headers=_bearer(new_key))
    assert created.status_code == 201
    cmp_id = created.json()["id"]
    assert client.delete(f"/api/v1/cmps/{cmp_id}", headers=admin).status_code == 204
    assert client.delete(f"/api/v1/keys/{made.json()['id']}", headers=admin).status_code == 204
    events = client.get("/api/v1/audit", headers=admin).json()["data"]
    newest = [(e["actor"], e["action"], e["target"]) for e in events[:3]]
    assert newest == [
        ("key:the-admin", "key.revoke", "ci-bot"),
        ("key:the-admin", "cmp.delete", f"cmp {cmp_id}"),
        ("key:the-admin", "key.create", "ci-bot"),
    ]
    assert events[1]["detail"]["name"] == "reach"  # what was deleted, not only its id
    assert [e["target"] for e in events[3:]] == ["the-admin", "the-writer", "the-reader"]


def test_open_on_loopback_until_a_key_is_made(api: TestClient, database: Database) -> None:
    assert api.get("/api/v1/cmps").status_code == 200  # zero setup: no key
    with database.transaction() as session:
        create_key(session, name="first", role=Role.READER, actor="test")
    api.app.state.keys.forget_all()  # type: ignore[attr-defined]
    assert api.get("/api/v1/cmps").status_code == 401
    with database.transaction() as session:
        revoke_key(session, name_or_id="first", actor="test")
    api.app.state.keys.forget_all()  # type: ignore[attr-defined]
    assert api.get("/api/v1/cmps").status_code == 401  # revoking never reopens it


def test_beyond_loopback_keys_are_always_required(database: Database, db_url: str) -> None:
    settings = Settings(database_url=db_url, host="0.0.0.0", viewer_port=0, job_runner="none")
    with pytest.raises(AccessRuleError, match="cmpdb keys create --role admin"):
        check_access(settings, database)
    key = "k" * 40
    with_key = Settings(database_url=db_url, host="0.0.0.0", admin_key=key)
    check_access(with_key, database)  # stored at start, as an admin key
    app = create_app(settings)
    with TestClient(app) as client:
        assert client.get("/api/v1/cmps", headers=_bearer(key)).status_code == 200
        with database.transaction() as session:
            revoke_key(session, name_or_id=f"bootstrap-{access.lookup_prefix(key)[:8]}", actor="t")
        app.state.keys.forget_all()
        # no key left: everything is refused, never opened to the network
        assert client.get("/api/v1/cmps").status_code == 401
        assert client.get("/api/v1/cmps", headers=_bearer(key)).status_code == 401
    # the environment cannot bring a revoked key back
    with pytest.raises(AccessRuleError):
        check_access(with_key, database)


def test_short_admin_key_is_refused(database: Database, db_url: str) -> None:
    settings = Settings(database_url=db_url, admin_key="short")
    with pytest.raises(ValueError, match="needs at least 32"):
        check_access(settings, database)


def test_real_hash_parameters() -> None:
    key = access.new_key()
    stored = access.hash_key(key)
    assert stored.startswith("$argon2id$") and key not in stored
    assert "m=65536,t=3" in stored  # pwdlib's recommended cost: 64 MiB, 3 passes
    assert len(key) == len("cmpdb_") + 43  # 256 random bits, url-safe base64


def test_a_revoked_key_ends_its_open_event_stream(keyed, monkeypatch) -> None:
    """An open stream kept sending for 38 s after its key was revoked on the same server."""
    import threading
    import time

    import fastapi.routing

    monkeypatch.setattr(fastapi.routing, "_PING_INTERVAL", 0.2)  # a line at least every 0.2 s
    client, keys = keyed
    admin, reader = _bearer(keys[Role.ADMIN]), _bearer(keys[Role.READER])
    cmp_id = client.post("/api/v1/cmps", json=cmp_create_body(), headers=admin).json()["id"]
    job = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}, headers=admin)
    job_id = job.json()["id"]  # nothing runs it: the stream would stay open for ever
    listed = client.get("/api/v1/keys", headers=admin).json()["data"]
    reader_id = next(k["id"] for k in listed if k["role"] == "reader")
    revoked_at: list[float] = []

    def revoke() -> None:
        time.sleep(0.5)
        assert client.delete(f"/api/v1/keys/{reader_id}", headers=admin).status_code == 204
        revoked_at.append(time.monotonic())

    thread = threading.Thread(target=revoke)
    lines: list[str] = []
    with client.stream("GET", f"/api/v1/jobs/{job_id}/events", headers=reader) as stream:
        thread.start()
        for line in stream.iter_lines():  # ends when the server ends the stream
            lines.append(line)
            if revoked_at and time.monotonic() - revoked_at[0] > 5.0:
                break  # still open 5 s after: the assertion below fails (no hang)
    ended_at = time.monotonic()
    thread.join()
    assert 'data: {"status": "queued"}' in lines
    assert revoked_at and ended_at - revoked_at[0] < 2.0  # s: within a few 0.2 s polls
