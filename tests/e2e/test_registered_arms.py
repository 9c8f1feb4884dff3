"""The three arms ../shared holds, registered as a user would (``cmpdb robots add``): the
Panda from Menagerie (position servos, converted), the UR5e and the Kinova Gen3 from plain
MJCF files. On each: ``cmpdb reproduce reach`` converges on all 8 targets of the 14 cm
circle with a median of <= 3 executions, the learning matrix converges on every reachable
movement, and an expand job learns through the API (the embedded workers load the arm from
the database)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.robot_models import DatabaseRobots
from server.api.main import create_app
from server.experiments.matrix import run_matrix
from server.experiments.reach import reach_offsets_m
from server.experiments.reachability import reachable
from server.learning.demos import reach_dmp
from server.learning.sim.plan import ExecutionPlan
from server.settings import Settings
from tests.robot_models import SHARED_ARMS, shared_arm_cli_args

pytestmark = pytest.mark.slow
REPO_ROOT = Path(__file__).resolve().parents[2]
ARMS = tuple(SHARED_ARMS)
#: Expand queries (goal offsets [m]): the third lies between the first two, so it starts
#: from a GPR estimate of them.
EXPAND_QUERIES = [[0.12, 0.0], [0.0, 0.12], [0.085, 0.085]]


def _cmpdb(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "server.cli.main", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "COLUMNS": "200"},
    )


@pytest.fixture(scope="module")
def registered(tmp_path_factory: pytest.TempPathFactory) -> str:
    """An SQLite database with the three arms registered by the CLI."""
    folder = tmp_path_factory.mktemp("arms")
    url = f"sqlite:///{folder / 'arms.sqlite3'}"
    for arm in ARMS:
        done = _cmpdb("robots", "add", *shared_arm_cli_args(arm), "--database-url", url, cwd=folder)
        assert done.returncode == 0, done.stdout + done.stderr
        assert f"registered {arm}:" in done.stdout
    return url


@pytest.mark.parametrize("arm", ARMS)
def test_reach_converges_on_all_eight_targets(registered: str, arm: str, tmp_path: Path) -> None:
    database = Database.connect(registered)
    try:
        robot = DatabaseRobots(database).load_robot(arm)
    finally:
        database.close()
    for offset in reach_offsets_m():  # the 14 cm circle fits each arm: no scaling needed
        plan = ExecutionPlan(reach_dmp(robot, offset), robot.timestep_s)
        assert reachable(robot, plan.p_d_m), (arm, offset)
    out = tmp_path / "reach"
    done = _cmpdb(
        "reproduce", "reach", "--robot", arm, "--out", str(out), "--database-url", registered,
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    report = json.loads((out / "reach.json").read_text())
    targets = report["targets"]
    for t in targets:
        print(
            f"{arm} reach {np.round(t['goal_offset_m'][:2], 3).tolist()}: I={t['iterations']} "
            f"executions {t['executions']} mean {t['initial_mean_error_m'] * 1e3:.2f} -> "
            f"{t['final_mean_error_m'] * 1e3:.3f} mm, max {t['final_max_error_m'] * 1e3:.3f} mm"
        )
    print(
        f"{arm} reach: stiff K_p for the same accuracy {report['stiff_kp_for_same_accuracy']:.0f}"
    )
    assert len(targets) == 8 and all(t["converged"] for t in targets), targets
    assert np.median([t["executions"] for t in targets]) <= 3  # measured 3 on each arm
    assert max(t["final_mean_error_m"] for t in targets) < 1e-3  # e_c: 1 mm mean


@pytest.mark.parametrize("arm", ARMS)
def test_the_learning_matrix_converges(registered: str, arm: str) -> None:
    database = Database.connect(registered)
    try:
        robot = DatabaseRobots(database).load_robot(arm)
    finally:
        database.close()
    rows = run_matrix(robot)
    done = []
    for row in rows:
        plan = ExecutionPlan(row.movement.dmp(robot), robot.timestep_s)
        if reachable(robot, plan.p_d_m):
            done.append(row)
    assert len(done) >= 15, [r.movement.name for r in done]  # measured: 20 of 20 reachable
    for r in rows:
        print(f"{arm} matrix {r.movement.name}: {r.to_dict()}")
    failed = [r.movement.name for r in done if not r.result.converged]
    assert failed == []
    # measured median 3-4, at most 8 executions
    assert np.median([r.result.executions for r in done]) <= 4


def _wait(client: TestClient, job_id: int, timeout_s: float = 600.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s")


@pytest.mark.parametrize("arm", ARMS)
def test_an_expand_job_works(registered: str, arm: str) -> None:
    settings = Settings(database_url=registered, viewer_port=0, job_workers=1)
    with TestClient(create_app(settings)) as client:
        body = {"type": "expand", "robot": arm, "queries": EXPAND_QUERIES}
        accepted = client.post("/api/v1/jobs", json=body)
        assert accepted.status_code == 202, accepted.text
        job = _wait(client, accepted.json()["id"])
        assert job["status"] == "succeeded", job
        cmps = [client.get(f"/api/v1/cmps/{i}").json() for i in job["result_cmp_ids"]]
        robot = client.get(f"/api/v1/robots/{arm}").json()
    print(f"{arm} expand: {job['query_results']}")
    assert [c["metadata"]["n_examples"] for c in cmps] == [0, 1, 2]  # one round per query
    assert all(c["gains"]["model_sha256"] == robot["model_sha256"] for c in cmps)
    assert all(c["mean_error_m"] < 1e-3 for c in cmps)
    # the interior query starts from the GPR estimate of the two before: no slower than zero
    first, _, interior = job["query_results"]
    assert interior["executions"] <= first["executions"]
