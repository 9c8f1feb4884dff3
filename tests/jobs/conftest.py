"""An app with a real embedded runner (worker processes) on a throwaway SQLite file."""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from server.api.main import create_app
from server.learning.demos import min_jerk_demo
from server.learning.robots import load_robot
from server.settings import Settings

warnings.filterwarnings("ignore", message="Using `httpx` with", category=UserWarning)
from fastapi.testclient import TestClient  # noqa: E402

#: Reaches of 0.5 s keep each job to a fraction of a second of simulation.
DURATION_S = 0.5
#: Jobs that must still run when the test acts on them (cancel, restart): 1.5 s reaches on
#: the reference engine take ~60 ms an execution, so e_c = 1 nm keeps them busy for seconds.
SLOW_JOB = {"e_c": 1e-9, "max_iterations": 40, "engine": "reference"}
SLOW_DURATION_S = 1.5


def jobs_settings(tmp_path, **overrides: Any) -> Settings:
    values: dict[str, Any] = {
        "database_url": f"sqlite:///{tmp_path / 'jobs.sqlite3'}",
        "viewer_port": 0,
        "job_runner": "embedded",
        "job_workers": 2,
    }
    return Settings(**{**values, **overrides})


@pytest.fixture
def jobs_api(tmp_path) -> Iterator[TestClient]:
    with TestClient(create_app(jobs_settings(tmp_path))) as client:
        yield client


def reach_body(
    offset_m: tuple[float, float, float], name: str = "reach", duration_s: float = DURATION_S
) -> dict[str, Any]:
    robot = load_robot("coman_arm")
    home = robot.home_ee_position_m()
    times, positions = min_jerk_demo(home, home + np.asarray(offset_m), duration_s, 200.0)
    return {
        "robot": "coman_arm",
        "name": name,
        "query": list(offset_m[:2]),
        "query_space": "goal_offset",
        "demonstration": {"times": times.tolist(), "positions": positions.tolist()},
    }


def wait_for(
    client: TestClient, job_id: int, done: Callable[[dict[str, Any]], bool], timeout_s: float = 90
) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = client.get(f"/api/v1/jobs/{job_id}").json()
        if done(job):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not get there in {timeout_s} s: {job}")


def finished(job: dict[str, Any]) -> bool:
    return job["status"] in ("succeeded", "partial", "failed", "cancelled", "interrupted")
