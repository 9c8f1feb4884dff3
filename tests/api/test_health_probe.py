"""GET /health checks the database at most once per HEALTH_DB_CHECK_S, and says so."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from server.api.routes import health


@dataclass
class FakePing:
    """Stands in for the database ping; ``answers`` False makes the next pings fail."""

    answers: bool = True
    calls: list[bool] = field(default_factory=list)

    def __call__(self, _database: Database) -> None:
        self.calls.append(self.answers)
        if not self.answers:
            raise OSError("database gone")


@pytest.fixture
def ping(api: TestClient, monkeypatch: pytest.MonkeyPatch) -> Iterator[FakePing]:
    fake = FakePing()
    monkeypatch.setattr(health, "ping", fake)
    monkeypatch.setattr(health, "HEALTH_DB_CHECK_S", 3600.0)
    monkeypatch.setattr(health, "HEALTH_DB_STALE_S", 3600.0)
    state = api.app.state  # type: ignore[attr-defined]
    state.health_probe = health.DatabaseProbe()
    yield fake
    del state.health_probe  # the shared app's next health check asks the real database


def test_health_reuses_a_recent_check(api: TestClient, ping: FakePing) -> None:
    for _ in range(20):
        assert api.get("/api/v1/health").json()["status"] == "ok"
    assert len(ping.calls) == 1
    ping.answers = False  # the database goes away: within the interval nothing asks it
    assert api.get("/api/v1/health").status_code == 200
    assert len(ping.calls) == 1


def test_health_degrades_once_the_check_is_due(
    api: TestClient, ping: FakePing, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert api.get("/api/v1/health").status_code == 200
    ping.answers = False
    monkeypatch.setattr(health, "HEALTH_DB_CHECK_S", 0.0)
    monkeypatch.setattr(health, "HEALTH_DB_STALE_S", 0.0)  # every request waits for its check
    response = api.get("/api/v1/health")
    assert (response.status_code, response.json()["status"]) == (503, "degraded")
    ping.answers = True
    assert api.get("/api/v1/health").json()["status"] == "ok"
    assert ping.calls == [True, False, True]


def test_a_due_check_runs_behind_the_answer(
    api: TestClient, ping: FakePing, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past HEALTH_DB_CHECK_S but within HEALTH_DB_STALE_S: the request gets the last answer
    and starts a check; a later request gets the check's answer."""
    assert api.get("/api/v1/health").status_code == 200
    ping.answers = False
    monkeypatch.setattr(health, "HEALTH_DB_CHECK_S", 0.0)
    first = api.get("/api/v1/health")
    probe = api.app.state.health_probe  # type: ignore[attr-defined]
    deadline = time.monotonic() + 10.0
    while len(ping.calls) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    while probe._running is not None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert first.status_code == 200  # the last answer, not a wait
    assert ping.calls == [True, False]
    assert api.get("/api/v1/health").status_code == 503
