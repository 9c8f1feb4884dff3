"""Robots, health, OpenAPI and the `cmpdb db upgrade` command."""

from __future__ import annotations

import json
import re
import time

import fastapi.routing
import httpx
import numpy as np
import pytest
from alembic.script import ScriptDirectory
from fastapi.testclient import TestClient
from sqlalchemy import inspect
from typer.testing import CliRunner

from db.engine import Database
from db.migrate import alembic_config
from server.api.main import create_app
from server.cli.app import app as cli
from server.learning.errors import InvalidInputError, ModelUnavailableError
from server.learning.robots import load_robot
from server.settings import Settings
from tests.client.conftest import serving
from tests.utils import cmp_create_body


def test_robot_description_matches_the_registry(api: TestClient) -> None:
    listing = api.get("/api/v1/robots").json()
    assert listing["count"] == len(listing["data"]) and "coman_arm" in {
        robot["name"] for robot in listing["data"]
    }
    described = api.get("/api/v1/robots/coman_arm").json()
    robot = load_robot("coman_arm")
    assert described["dof"] == robot.dof == len(described["joint_names"])
    error_m = np.abs(np.array(described["home_ee_position"]) - robot.home_ee_position_m()).max()
    assert error_m < 1e-12  # the registry's own number, only through JSON
    assert described["timestep"] == robot.timestep_s
    assert described["default_gains"]["low"]["kp_n_per_m"] == robot.gains["low"].kp_n_per_m


def test_health_reports_the_backend(api: TestClient, db_url: str) -> None:
    body = api.get("/api/v1/health").json()
    assert body["status"] == "ok" and "viewer_url" in body
    assert body["database"] == ("sqlite" if db_url.startswith("sqlite") else "postgresql")


class _BrokenRegistry:
    """A registry whose one robot cannot load its model (menagerie missing)."""

    def list_robots(self) -> list[str]:
        return ["ghost"]

    def load_robot(self, name: str):
        if name != "ghost":
            raise InvalidInputError("robot", f"unknown robot {name!r}")
        raise ModelUnavailableError("ghost: model files not found")


def test_unloadable_robot_is_503_and_left_out_of_the_list(tmp_path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'a.sqlite3'}", viewer_port=0)
    with TestClient(create_app(settings, robot_registry=_BrokenRegistry())) as client:
        assert client.get("/api/v1/robots").json() == {"data": [], "count": 0}
        response = client.get("/api/v1/robots/ghost")
        assert response.status_code == 503
        assert response.headers["content-type"] == "application/problem+json"


def test_openapi_documents_the_endpoints_with_examples(api: TestClient) -> None:
    spec = api.get("/api/v1/openapi.json").json()
    for path in (
        "/api/v1/cmps",
        "/api/v1/cmps/{cmp_id}",
        "/api/v1/cmps/{cmp_id}/trajectory",
        "/api/v1/cmps/{cmp_id}/export",
        "/api/v1/cmps/import",
        "/api/v1/robots",
        "/api/v1/robots/{robot}",
    ):
        assert path in spec["paths"], path
    schemas = spec["components"]["schemas"]
    assert schemas["CmpCreate"]["examples"][0]["robot"] == "coman_arm"
    assert "examples" in schemas["Problem"]
    get_cmp = spec["paths"]["/api/v1/cmps/{cmp_id}"]["get"]["responses"]
    assert "application/problem+json" in get_cmp["404"]["content"]
    assert get_cmp["200"]["content"]["application/json"]["schema"]["$ref"].endswith("CmpPublic")


def test_cli_db_upgrade_creates_the_schema(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'cli.sqlite3'}"
    result = CliRunner().invoke(cli, ["db", "upgrade", "--database-url", url])
    assert result.exit_code == 0, result.output
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert f"revision {head}" in " ".join(result.output.split())
    database = Database.connect(url)
    try:
        assert {"robots", "cmps", "jobs", "job_iterations"} <= set(
            inspect(database.engine).get_table_names()
        )
    finally:
        database.close()


def test_urls_are_printed_with_the_password_hidden(db_url: str) -> None:
    from sqlalchemy.engine import make_url

    from server.settings import redacted_url

    assert redacted_url("postgresql+psycopg://ann:s3cret@db:5432/cmp") == (
        "postgresql+psycopg://ann:***@db:5432/cmp"
    )
    assert "s3cret" not in redacted_url("not a url://ann:s3cret@x")
    if db_url.startswith("sqlite"):
        return
    # PostgreSQL here trusts local connections, so a password in the URL is accepted.
    with_password = make_url(db_url).set(password="s3cret-pw").render_as_string(False)
    result = CliRunner().invoke(cli, ["db", "upgrade", "--database-url", with_password])
    assert result.exit_code == 0, result.output
    assert "s3cret-pw" not in result.output and "***" in result.output


@pytest.mark.parametrize("password", ["s3cr3t-P@ss", "p%w/d:x@y#z?&=+ q"])
def test_an_unencoded_password_is_neither_shown_nor_sent(password: str) -> None:
    """SQLAlchemy cut such a password at its first '@' or '/': the rest was printed as the
    host (``auditor:***@ss@127.0.0.1``) and the driver's error repeated it."""
    from db.engine import make_engine
    from server.settings import redacted_url

    url = f"postgresql+psycopg://auditor:{password}@127.0.0.1:5432/cmp"
    assert redacted_url(url) == "postgresql+psycopg://***@127.0.0.1:5432/cmp"
    with pytest.raises(ValueError, match="percent-encode") as refused:
        make_engine(url)
    assert not any(part in str(refused.value) for part in ("ss@", "y#z", password))
    result = CliRunner().invoke(cli, ["db", "upgrade", "--database-url", url])
    assert result.exit_code != 0
    assert "ss@" not in result.output and "y#z" not in result.output


def test_cors_is_off_by_default_and_allows_configured_origins(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'cors.sqlite3'}"
    origin = {"Origin": "https://lab.example.org"}
    with TestClient(create_app(Settings(database_url=url, viewer_port=0))) as client:
        response = client.get("/api/v1/health", headers=origin)
        assert "access-control-allow-origin" not in response.headers
    allowed = Settings(database_url=url, viewer_port=0, cors_origins=["https://lab.example.org"])
    with TestClient(create_app(allowed)) as client:
        response = client.get("/api/v1/health", headers=origin)
        assert response.headers["access-control-allow-origin"] == "https://lab.example.org"
        other = client.get("/api/v1/health", headers={"Origin": "https://elsewhere.example"})
        assert "access-control-allow-origin" not in other.headers


def test_event_stream_is_documented_as_sent(tmp_path) -> None:
    # The OpenAPI said application/json (any schema) for GET /jobs/{id}/events.
    url = f"sqlite:///{tmp_path / 'events.sqlite3'}"
    settings = Settings(database_url=url, viewer_port=0, job_runner="none")
    with TestClient(create_app(settings)) as client:
        spec = client.get("/api/v1/openapi.json").json()
        cmp_id = client.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
        job_id = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()["id"]
        client.post(f"/api/v1/jobs/{job_id}/cancel").raise_for_status()
        stream = client.get(f"/api/v1/jobs/{job_id}/events")  # cancelled: it ends
    content = spec["paths"]["/api/v1/jobs/{job_id}/events"]["get"]["responses"]["200"]["content"]
    assert list(content) == ["text/event-stream"]
    item = content["text/event-stream"]["itemSchema"]
    assert stream.headers["content-type"].startswith("text/event-stream")
    blocks = [block for block in stream.text.split("\n\n") if block]
    events = [dict(line.split(": ", 1) for line in block.splitlines()) for block in blocks]
    statuses = [json.loads(event["data"])["status"] for event in events]
    assert statuses == ["queued", "cancelled"]
    for event in events:
        assert set(event) == set(item["required"])
        assert re.fullmatch(item["properties"]["id"]["pattern"], event["id"])
        assert event["event"] in item["properties"]["event"]["enum"]


def test_a_queued_jobs_stream_pings_while_silent(tmp_path, monkeypatch) -> None:
    # Proxies cut a stream idle for about 60 s. FastAPI's EventSourceResponse sends ": ping"
    # after _PING_INTERVAL seconds without an event (the module global it reads each time).
    assert fastapi.routing._PING_INTERVAL == 15.0  # [s]: a quarter of the proxies' 60 s
    ping_s = 0.2
    monkeypatch.setattr(fastapi.routing, "_PING_INTERVAL", ping_s)
    url = f"sqlite:///{tmp_path / 'ping.sqlite3'}"
    app = create_app(Settings(database_url=url, viewer_port=0, job_runner="none"))
    # Over real HTTP: a read timeout of 10 intervals (2 s) fails the test if no byte comes.
    timeout = httpx.Timeout(10.0, read=10 * ping_s)
    with serving(app) as base_url, httpx.Client(base_url=base_url, timeout=timeout) as http:
        cmp_id = http.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
        job_id = http.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()["id"]
        with http.stream("GET", f"/api/v1/jobs/{job_id}/events") as stream:
            lines = stream.iter_lines()
            queued = [next(lines) for _ in range(4)]  # the job stays queued: nothing runs it
            start = time.monotonic()
            ping = [next(lines) for _ in range(2)]
            waited_s = time.monotonic() - start
            held = []  # connections checked out, sampled between the stream's 0.2 s polls
            for _ in range(10):
                held.append(app.state.db.engine.pool.checkedout())
                time.sleep(0.02)
    assert queued == ["event: status", 'data: {"status": "queued"}', "id: 0.1", ""]
    assert ping == [": ping", ""]  # a comment: EventSource clients (and ours) skip it
    assert waited_s < 10 * ping_s
    assert min(held) == 0  # the 404 check's session is closed: a long stream holds none
