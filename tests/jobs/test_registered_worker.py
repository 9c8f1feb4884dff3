"""Team mode with a registered robot: ``cmpdb robots add`` stores a model from a file on
PostgreSQL, the file is deleted, and a ``cmpdb worker`` started elsewhere (it has never
seen the file) learns a CMP of that robot from the model's bytes in the database."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.api.main import create_app
from server.learning.demos import min_jerk_demo
from server.learning.robots.bundle import ModelBundle
from server.settings import Settings
from tests.jobs.conftest import finished, wait_for
from tests.robot_models import HOME, write_tiny_arm

pytestmark = pytest.mark.slow
TIMEOUT_S = 120.0


def _cmpdb(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli.main", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env={**os.environ, "COLUMNS": "200"},
    )


def test_a_worker_that_never_saw_the_file_learns_with_it(
    fresh_db_url: Callable[[str], str], tmp_path: Path
) -> None:
    url = fresh_db_url("postgresql")  # skipped without PostgreSQL; fails when CI=true
    folder = tmp_path / "lab-arm"
    path = write_tiny_arm(folder)
    sha256 = ModelBundle.from_file(path).sha256
    home = f"--home={','.join(map(str, HOME))}"
    added = _cmpdb(
        "robots", "add", "lab_arm", "--mjcf", str(path), "--ee-site", "tool", home,
        "--database-url", url, cwd=tmp_path,
    )  # fmt: skip
    assert added.returncode == 0, added.stdout + added.stderr
    assert f"model {sha256[:12]}" in added.stdout
    shutil.rmtree(folder)  # from now on the model exists only in the database
    elsewhere = tmp_path / "worker-host"
    elsewhere.mkdir()
    settings = Settings(database_url=url, viewer_port=0, job_runner="procrastinate")
    with TestClient(create_app(settings)) as client:
        robot = client.get("/api/v1/robots/lab_arm").json()
        assert robot["model_sha256"] == sha256 and robot["source"] == "mjcf"
        start = np.asarray(robot["home_ee_position"])
        times, positions = min_jerk_demo(start, start + np.array([0.05, -0.04, 0.0]), 1.0, 200.0)
        body = {
            "robot": "lab_arm",
            "name": "reach",
            "query": [0.05, -0.04],
            "query_space": "goal_offset",
            "demonstration": {"times": times.tolist(), "positions": positions.tolist()},
        }
        cmp_id = client.post("/api/v1/cmps", json=body).json()["id"]
        job = client.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id}).json()
        log = tmp_path / "worker.log"
        with log.open("wb") as out:
            worker = subprocess.Popen(
                [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url,
                 "--burst"],
                cwd=elsewhere, stdout=out, stderr=subprocess.STDOUT,
            )  # fmt: skip
        try:
            done = wait_for(client, job["id"], finished, timeout_s=TIMEOUT_S)
            worker.wait(timeout=TIMEOUT_S)
        finally:
            if worker.poll() is None:
                worker.kill()
                worker.wait()
        cmp = client.get(f"/api/v1/cmps/{cmp_id}").json()
    assert done["status"] == "succeeded", (done, log.read_text(errors="replace"))
    assert worker.returncode == 0
    assert cmp["status"] == "learned" and cmp["mean_error_m"] < 1e-3  # e_c: 1 mm mean
    assert cmp["gains"]["model_sha256"] == sha256  # learned on the stored model
    assert not any(elsewhere.iterdir())  # the worker wrote no copy of the model
