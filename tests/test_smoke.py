"""The service skeleton: the app starts and answers its health check and OpenAPI."""

from __future__ import annotations

from fastapi.testclient import TestClient

from server import __version__
from server.api.main import create_app
from server.settings import Settings


def test_health_and_docs(tmp_path) -> None:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'smoke.sqlite3'}", viewer_port=0)
    with TestClient(create_app(settings)) as client:
        health = client.get("/api/v1/health")
        assert health.status_code == 200
        body = health.json()
        assert body["status"] == "ok" and body["version"] == __version__
        assert body["database"] == "sqlite"
        assert client.get("/api/v1/openapi.json").json()["info"]["title"] == "cmpdb"
        assert client.get("/api/v1/docs").status_code == 200
