"""Scenes with contact: every iteration's peak contact force is stored, listed and streamed
(issue 13: "Each iteration's peak contact force is stored and streamed")."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient

from tests.jobs.conftest import finished, reach_body, wait_for


def _learn(client: TestClient, robot: str) -> tuple[dict, list[dict]]:
    body = {**reach_body((0.14, 0.0, 0.0), f"reach {robot}"), "robot": robot}
    created = client.post("/api/v1/cmps", json=body)
    assert created.status_code == 201, created.text
    job = {"type": "learn", "cmp_id": created.json()["id"], "max_iterations": 2}
    job_id = client.post("/api/v1/jobs", json=job).json()["id"]
    done = wait_for(client, job_id, finished, timeout_s=120)
    rows = client.get(f"/api/v1/jobs/{job_id}/iterations?include=trajectory").json()["data"]
    return done, rows


@pytest.mark.slow  # a hammer job: not in make test-fast
def test_peak_contact_force_is_stored_and_streamed(jobs_api: TestClient) -> None:
    job, rows = _learn(jobs_api, "coman_arm_obstacle")
    assert rows, job
    # the hand meets the box 8 cm into the 14 cm reach: a force of tens of newtons or more
    assert all(row["peak_contact_force_n"] > 10.0 for row in rows)
    for row in rows:  # the decimated force curve for the viewer's chart, and its peak
        curve = row["trajectory"]["contact_force_n"]
        assert len(curve) == len(row["trajectory"]["times_s"])
        assert 0.0 < max(curve) <= row["peak_contact_force_n"] + 1e-9
    stream = jobs_api.get(f"/api/v1/jobs/{job['id']}/events").text
    streamed = [
        json.loads(line[len("data: ") :])
        for line in stream.splitlines()
        if line.startswith("data: ") and "peak_contact_force_n" in line
    ]
    assert [e["peak_contact_force_n"] for e in streamed] == [
        row["peak_contact_force_n"] for row in rows
    ]

    _, free = _learn(jobs_api, "coman_arm")  # no scene: no contact, no curve
    assert free and all(row["peak_contact_force_n"] == 0.0 for row in free)
    assert all("contact_force_n" not in row["trajectory"] for row in free)
