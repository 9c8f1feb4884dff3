"""GET /api/v1/ready: the database, the job runner (the embedded pool, or procrastinate's
queue and its live workers) and the live view; 503 naming the failing check."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from fastapi.testclient import TestClient

from server.api.main import create_app
from server.settings import Settings
from tests.jobs.conftest import jobs_settings
from tests.utils import free_port

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_embedded_service_with_its_viewer_is_ready(tmp_path) -> None:
    port = free_port()
    with TestClient(create_app(jobs_settings(tmp_path, viewer_port=port))) as client:
        response = client.get("/api/v1/ready")
    assert response.status_code == 200, response.text
    checks = response.json()["checks"]
    assert all(check["ok"] for check in checks.values()), checks
    assert "embedded" in checks["jobs"]["detail"]
    assert checks["viewer"]["detail"].endswith(str(port))


def test_team_mode_is_ready_only_with_a_live_worker(fresh_db_url) -> None:
    url = fresh_db_url("postgresql")
    settings = Settings(database_url=url, viewer_port=0, job_runner="procrastinate")
    with TestClient(create_app(settings)) as client:
        waiting = client.get("/api/v1/ready")
        assert waiting.status_code == 503
        assert "no live `cmpdb worker`" in waiting.json()["checks"]["jobs"]["detail"]
        command = [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url]
        worker = subprocess.Popen(
            command,
            cwd=REPO_ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            deadline = time.monotonic() + 60
            while client.get("/api/v1/ready").status_code != 200:
                assert time.monotonic() < deadline, "the worker never showed as live"
                time.sleep(0.2)
            detail = client.get("/api/v1/ready").json()["checks"]["jobs"]["detail"]
            assert "1 live worker" in detail
        finally:
            os.killpg(worker.pid, signal.SIGKILL)
            worker.wait(timeout=10)
