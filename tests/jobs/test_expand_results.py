"""An expand job goes on after a query it cannot learn, reports every query, and ends
``partial`` (issue 15, part 3)."""

from __future__ import annotations

import math

import pytest
from fastapi.testclient import TestClient

from tests.jobs.conftest import finished, wait_for

#: The middle goal lies 0.8 m from the hand of an arm 0.4 m long: no TP tracks it.
QUERIES = [[0.1, 0.0], [0.8, 0.0], [0.0, 0.1]]


@pytest.mark.slow  # an expand job: not in make test-fast
def test_expand_goes_on_after_a_failed_query(jobs_api: TestClient) -> None:
    body = {"type": "expand", "robot": "coman_arm", "queries": QUERIES}  # 15 executions
    accepted = jobs_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    job = wait_for(jobs_api, accepted.json()["id"], finished, timeout_s=180)
    assert job["status"] == "partial", job
    results = job["query_results"]
    assert [r["index"] for r in results] == [0, 1, 2]  # every query tried, in order
    first, unreachable, last = results
    assert first["outcome"] == "learned" and first["cmp_id"] is not None
    assert unreachable["outcome"] == "failed" and unreachable["cmp_id"] is None
    assert unreachable["reason"] and unreachable["reason"] in job["failure_reason"]
    assert "1 of 3 queries failed" in job["failure_reason"]
    assert last["outcome"] in ("learned", "stored_generalized") and last["cmp_id"] is not None
    assert job["result_cmp_ids"] == [first["cmp_id"], last["cmp_id"]]
    for result in (first, last):  # met e_c (1 mm) from a start that did not
        assert result["final_mean_error_m"] < 1e-3 < result["initial_mean_error_m"] or (
            result["outcome"] == "stored_generalized"
        )
        assert result["executions"] >= result["iterations"] >= 0
    assert unreachable["initial_mean_error_m"] is None or math.isfinite(
        unreachable["initial_mean_error_m"]
    )
    stored = jobs_api.get("/api/v1/cmps", params={"robot": "coman_arm"}).json()
    assert sorted(c["id"] for c in stored["data"]) == sorted(job["result_cmp_ids"])
    events = jobs_api.get(f"/api/v1/jobs/{job['id']}/events").text  # the stream ends
    assert "partial" in events
