"""A hardware job's executions reach the viewer (issue 24: "streams it over SSE, shows it in
the viewer"): the logs a robot posted, with their postures, are the frames the live view
reads from the database and draws, and the iterations of the job's SSE stream.

The logs are written here (as tests/api/test_hardware_jobs.py does), with q: each execution
a different posture ramp, so that a frame read from the wrong execution or sample shows.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from server.api.main import create_app
from server.settings import Settings
from tests.utils import cmp_create_body, free_port, hardware_log
from web_viewer import LiveView
from web_viewer.database import DatabaseViewerProvider

JOBS = "/api/v1/jobs"
#: Every step this far off p_d [m]: 0.1 mm, a tenth of the default e_c per step, so that the
#: learning execution meets e_c and the fixed-TP check after it ends the job.
ERROR_M = 1e-4


@pytest.fixture
def database_url(tmp_path: Path) -> str:
    return f"sqlite:///{tmp_path / 'cmpdb.sqlite3'}"


@pytest.fixture
def api(database_url: str) -> Iterator[TestClient]:
    with TestClient(create_app(Settings(database_url=database_url, viewer_port=0))) as client:
        yield client  # on loopback with no key: every role


def _log(spec: dict[str, Any], claim: str, ramp_rad: float) -> dict[str, Any]:
    L, dof = spec["n_steps"], len(spec["start_qpos"])
    q = np.asarray(spec["start_qpos"]) + np.linspace(0.0, ramp_rad, L)[:, None] * np.ones(dof)
    p_d = np.tile([0.3, 0.0, 0.2], (L, 1)) + np.linspace(0.0, 0.1, L)[:, None] * [1, 0, 0]
    motion = {"q": q.tolist(), "q_dot": np.zeros((L, dof)).tolist()}
    return hardware_log(spec, claim, p_d, ERROR_M, spec["w"], **motion)


def _run_hardware_job(api: TestClient) -> tuple[int, list[dict[str, Any]], float]:
    """A hardware job through its claim and two posted executions: (id, the logs, dt_s)."""
    cmp_id = api.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
    job_id = api.post(JOBS, json={"type": "hardware", "cmp_id": cmp_id}).json()["id"]
    claim = api.post(f"{JOBS}/{job_id}/claim", json={"client": "arm"}).json()["claim"]
    logs, spec = [], {"done": False}
    while True:
        spec = api.post(f"{JOBS}/{job_id}/executions/next", json={"claim": claim}).json()
        if spec["done"]:
            break
        logs.append(_log(spec, claim, ramp_rad=0.1 * (1 + len(logs))))
        reply = api.post(f"{JOBS}/{job_id}/executions", json=logs[-1])
        assert reply.status_code == 200, reply.text
        assert len(logs) < 5, "the job did not end"
    assert api.get(f"{JOBS}/{job_id}").json()["status"] == "succeeded"
    return job_id, logs, spec["dt_s"]


def test_the_viewer_reads_and_draws_a_hardware_jobs_executions(
    api: TestClient, database_url: str
) -> None:
    job_id, logs, dt_s = _run_hardware_job(api)
    assert len(logs) == 2  # the learning execution and the fixed-TP check
    database = Database.connect(database_url)
    try:
        provider = DatabaseViewerProvider(database)
        [summary] = [job for job in provider.jobs() if job.id == str(job_id)]
        assert (summary.robot, summary.status, summary.iterations_done) == (
            "coman_arm",
            "succeeded",
            2,
        )
        frames = provider.frames(str(job_id))
        assert [frame.iteration for frame in frames] == [0, 1]
        assert [frame.final for frame in frames] == [False, True]
        for frame, log in zip(frames, logs, strict=True):
            steps = np.rint(frame.times_s / dt_s).astype(int)  # the samples the row kept
            assert steps[0] == 0 and steps[-1] == len(log["times_s"]) - 1
            assert np.allclose(frame.path_m, np.asarray(log["p_m"])[steps])
            assert np.allclose(frame.desired_m, np.asarray(log["p_d_m"])[steps])
            assert np.allclose(frame.qpos, np.asarray(log["q"])[steps])
            assert frame.e_p == pytest.approx(log["e_p"])

        view = LiveView(provider, port=free_port())  # no threads: poll_once by hand
        try:
            view.poll_once()
            assert view.controls.job.value == str(job_id)
            assert view.controls.iteration.value == 1
            _, e_p = view.error_plot.handle.data
            assert np.allclose(e_p, [log["e_p"] for log in logs])
            assert view.playback is not None  # the arm replays the posted postures
            assert np.array_equal(view.playback.qpos, frames[-1].qpos)
        finally:
            view.server.stop()
    finally:
        database.close()


def test_a_hardware_jobs_executions_stream_over_sse(api: TestClient) -> None:
    job_id, logs, _ = _run_hardware_job(api)
    body = api.get(f"{JOBS}/{job_id}/events").text  # a finished job's stream ends
    events = [
        (block["event"], json.loads(block["data"]))
        for block in (
            dict(line.split(": ", 1) for line in chunk.splitlines() if ": " in line)
            for chunk in body.split("\n\n")
        )
        if "event" in block
    ]
    iterations = [data for kind, data in events if kind == "iteration"]
    assert [row["iteration"] for row in iterations] == [0, 1]
    assert [row["e_p"] for row in iterations] == pytest.approx([log["e_p"] for log in logs])
    assert events[-1] == ("status", {"status": "succeeded"})
