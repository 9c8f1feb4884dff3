"""A CMP records the model it was learned on (``model_sha256`` in its gains record), and GPR
never combines CMPs learned on different models: an expand job says how many it left out."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from db.models import CmpRecord
from server.jobs.gains import check_gains_record, compatible, same_model
from server.learning.errors import InvalidInputError
from server.learning.robots import ImpedanceGains, load_robot
from tests.jobs.conftest import finished, wait_for

GAINS = ImpedanceGains(500.0, 40.0, 1.0)
RECORD = {"kp_n_per_m": 500.0, "kd_ns_per_m": 40.0, "kn_nms_per_rad": 1.0, "ki": 0.0,
          "kq_nm_per_rad": 0.0, "engine": "exact"}  # fmt: skip
OURS, THEIRS = "a" * 64, "b" * 64


def test_the_model_hash_decides_compatibility() -> None:
    assert compatible({**RECORD, "model_sha256": OURS}, GAINS, OURS)
    assert not compatible({**RECORD, "model_sha256": THEIRS}, GAINS, OURS)
    # learned before models were hashed (built-in arms only): today's model
    assert compatible(RECORD, GAINS, OURS) and same_model(RECORD, OURS)
    assert compatible({**RECORD, "model_sha256": THEIRS}, GAINS)  # "" checks no model
    check_gains_record({**RECORD, "model_sha256": OURS})
    with pytest.raises(InvalidInputError, match="64 lowercase hex digits"):
        check_gains_record({**RECORD, "model_sha256": "not-a-hash"})


def _expand(client: TestClient, queries: list[list[float]]) -> dict:
    body = {"type": "expand", "robot": "coman_arm", "queries": queries}
    accepted = client.post("/api/v1/jobs", json=body)
    assert accepted.status_code == 202, accepted.text
    return wait_for(client, accepted.json()["id"], finished, timeout_s=180)


@pytest.mark.slow
def test_an_expand_job_leaves_out_and_counts_cmps_of_another_model(
    jobs_api: TestClient,
) -> None:
    first = _expand(jobs_api, [[0.1, 0.0]])
    assert first["status"] == "succeeded", first
    (cmp_id,) = first["result_cmp_ids"]
    cmp = jobs_api.get(f"/api/v1/cmps/{cmp_id}").json()
    assert cmp["gains"]["model_sha256"] == load_robot("coman_arm").model_sha256
    assert "excluded_other_model" not in first["query_results"][0] or (
        first["query_results"][0]["excluded_other_model"] == 0
    )
    # As a CMP imported from a database whose coman_arm had another model would be.
    database = jobs_api.app.state.db  # type: ignore[attr-defined]
    with database.transaction() as session:
        record = session.get(CmpRecord, cmp_id)
        assert record is not None and record.gains is not None
        record.gains = {**record.gains, "model_sha256": THEIRS}
    second = _expand(jobs_api, [[0.1, 0.03]])
    assert second["status"] == "succeeded", second
    (result,) = second["query_results"]
    assert result["excluded_other_model"] == 1
    new = jobs_api.get(f"/api/v1/cmps/{second['result_cmp_ids'][0]}").json()
    assert new["metadata"]["n_examples"] == 0  # learned from zero: nothing to generalize from
    refused = jobs_api.post("/api/v1/generalize", json={"robot": "coman_arm", "query": [0.1, 0.01]})
    # the one compatible example is the new CMP: GPR over it alone, never with the foreign one
    assert refused.status_code == 200, refused.text
    assert refused.json()["n_examples"] == 1
