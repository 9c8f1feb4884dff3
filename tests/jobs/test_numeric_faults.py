"""Absurd gains and learning settings end a job as ``failed`` with the reason, and no NaN or
Inf reaches any table (checked by a query over every column) (issue 12, numeric faults)."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import String, cast, func, or_, select

from db.base import Base
from tests.jobs.conftest import finished, reach_body, wait_for

ABSURD = [
    {"alpha_t": 1e7, "beta_t": 1e7},  # eps far beyond any motor: the TP runs away
    {"p0": 1e6, "lambda": 0.5},  # a covariance that forgets everything every step
    {"alpha_t": 1e7, "beta_t": 0.0, "p0": 1e6},
]


def _non_finite_cells(database) -> dict[str, int]:
    """Per table, rows whose any column, read as text, holds NaN or Infinity."""
    found = {}
    with database.read() as session:
        for table in Base.metadata.sorted_tables:
            as_text = [func.lower(cast(column, String)) for column in table.columns]
            hits = or_(*[t.like(f"%{word}%") for t in as_text for word in ("nan", "infinity")])
            count = session.scalar(select(func.count()).select_from(table).where(hits))
            if count:
                found[table.name] = int(count)
    return found


@pytest.mark.slow  # one job per setting: not in make test-fast
@pytest.mark.parametrize("settings", ABSURD)
def test_absurd_learning_settings_fail_cleanly(jobs_api: TestClient, settings) -> None:
    created = jobs_api.post("/api/v1/cmps", json=reach_body((0.1, 0.0, 0.0), "absurd"))
    cmp_id = created.json()["id"]
    body = {"type": "learn", "cmp_id": cmp_id, "max_iterations": 8, **settings}
    accepted = jobs_api.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    job = wait_for(jobs_api, accepted.json()["id"], finished)
    assert job["status"] == "failed", job
    assert job["failure_reason"].startswith(("diverged", "stopped")), job["failure_reason"]
    cmp = jobs_api.get(f"/api/v1/cmps/{cmp_id}").json()
    assert cmp["status"] != "learned" and cmp["tp"] is None  # nothing half-written
    assert _non_finite_cells(jobs_api.app.state.db) == {}  # type: ignore[attr-defined]
