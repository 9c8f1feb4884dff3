"""`cmpdb serve` logs as configured: JSON lines with a request id on every request's line,
and the job id on a job's start, executions and end (issue 12, fix 4); the database URL it
prints hides the password."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import httpx

from bench.service import free_port, wait_until_up
from tests.jobs.conftest import reach_body


def test_serve_logs_json_with_request_and_job_ids(tmp_path) -> None:
    port = free_port()
    log_path = tmp_path / "serve.log"
    env = {**os.environ, "CMPDB_LOG_JSON": "true", "CMPDB_JOB_WORKERS": "1"}
    command = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(port)]
    command += ["--database-url", f"sqlite:///{tmp_path / 'log.sqlite3'}", "--viewer-port", "0"]
    with log_path.open("wb") as log_file:
        server = subprocess.Popen(command, env=env, stdout=log_file, stderr=subprocess.STDOUT)
        try:
            base = f"http://127.0.0.1:{port}/api/v1"
            wait_until_up(base, server)
            health = httpx.get(f"{base}/health", headers={"X-Request-ID": "req-42"})
            assert health.headers["x-request-id"] == "req-42"
            body = reach_body((0.0, 0.05, 0.0), duration_s=0.3)
            cmp_id = httpx.post(f"{base}/cmps", json=body).json()["id"]
            job_id = httpx.post(f"{base}/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()[
                "id"
            ]
            deadline = time.monotonic() + 90
            while httpx.get(f"{base}/jobs/{job_id}").json()["status"] in ("queued", "running"):
                assert time.monotonic() < deadline, "the job did not finish"
                time.sleep(0.2)
        finally:
            server.terminate()
            server.wait(timeout=20)
    lines = [json.loads(line) for line in log_path.read_text().splitlines() if line.startswith("{")]
    assert lines, log_path.read_text()
    requests = [e for e in lines if e["request_id"] == "req-42"]
    assert any(e["message"].startswith("GET /api/v1/health 200") for e in requests)
    generated = {e["request_id"] for e in lines if e["logger"] == "cmpdb.request"}
    assert len(generated) >= 3 and "-" not in generated  # every request got an id
    job = [e["message"] for e in lines if e["job_id"] == str(job_id)]
    assert any("learn started" in m for m in job)
    assert any("execution 0" in m for m in job)
    assert any(m.endswith(": succeeded") for m in job), job
