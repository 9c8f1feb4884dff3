"""POST/GET/PATCH/DELETE /api/v1/cmps and the trajectory, against the app on both backends."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from db.engine import Database
from db.repository import cmps as repo
from server.api.schemas.cmps import MAX_SAMPLES
from tests.utils import cmp_create_body

CMPS = "/api/v1/cmps"


def _create(api: TestClient, **extra) -> dict:
    response = api.post(CMPS, json=cmp_create_body(**extra))
    assert response.status_code == 201, response.text
    return response.json()


def test_create_fits_the_dmp_to_the_demonstration(api: TestClient) -> None:
    body = cmp_create_body()
    response = api.post(CMPS, json=body)
    assert response.status_code == 201
    cmp = response.json()
    assert response.headers["location"] == f"{CMPS}/{cmp['id']}"
    assert (cmp["status"], cmp["provenance"], cmp["version"], cmp["tp"]) == (
        "untrained",
        "zero",
        1,
        None,
    )
    assert cmp["query"] == [0.1, 0.0] and cmp["query_space"] == "goal_offset"
    assert np.array(cmp["dmp"]["w"]).shape == (3, 20)
    demo = np.array(body["demonstration"]["positions"])
    # The default fit (smoothing "auto") fits y0 and g with the weights, as noisy as any
    # sample: measured 12 um from the first sample of this clean reach.
    assert np.abs(np.array(cmp["dmp"]["y0"]) - demo[0]).max() < 1e-4  # 0.1 mm
    assert np.abs(np.array(cmp["dmp"]["g"]) - demo[-1]).max() < 1e-4
    # The desired motion reproduces the demonstration.
    motion = api.get(f"{CMPS}/{cmp['id']}/trajectory", params={"dt": 0.01}).json()
    times = np.array(motion["times"])
    positions = np.array(motion["positions"])
    assert np.allclose(np.diff(times), 0.01, atol=1e-12) and times[-1] >= 1.0 - 1e-9
    demo_at = np.column_stack(
        [np.interp(times, body["demonstration"]["times"], demo[:, d]) for d in range(3)]
    )
    err_m = np.abs(positions - demo_at).max()
    assert err_m < 1e-3  # 1 mm over a 10 cm reach with 20 bases
    assert np.abs(positions[-1] - demo[-1]).max() < 1e-3  # reaches the goal within 1 mm
    assert np.array(motion["velocities"]).shape == positions.shape


def test_get_list_patch_delete(api: TestClient) -> None:
    first = _create(api, name="a")
    second = _create(api, name="b", query=(0.0, 0.1))
    assert api.get(f"{CMPS}/{first['id']}").json() == first
    page = api.get(CMPS, params={"limit": 1, "offset": 1}).json()
    assert page["count"] == 2 and [c["id"] for c in page["data"]] == [second["id"]]
    assert api.get(CMPS, params={"robot": "coman_arm", "status": "learned"}).json() == {
        "data": [],
        "count": 0,
    }
    patched = api.patch(f"{CMPS}/{first['id']}", json={"name": "a2", "version": 1})
    assert patched.status_code == 200
    assert (patched.json()["name"], patched.json()["version"]) == ("a2", 2)
    # The cached body follows the new version.
    assert api.get(f"{CMPS}/{first['id']}").json()["name"] == "a2"
    assert api.get(CMPS).json()["data"][0]["version"] == 2
    stale = api.patch(f"{CMPS}/{first['id']}", json={"metadata": {"x": 1}, "version": 1})
    assert stale.status_code == 409
    assert stale.headers["content-type"] == "application/problem+json"
    assert api.delete(f"{CMPS}/{first['id']}", params={"version": 1}).status_code == 409
    assert api.delete(f"{CMPS}/{first['id']}", params={"version": 2}).status_code == 204
    assert api.get(f"{CMPS}/{first['id']}").status_code == 404
    assert api.delete(f"{CMPS}/{first['id']}").status_code == 404
    assert api.get(CMPS).json()["count"] == 1


def test_a_change_made_elsewhere_is_not_hidden_by_the_cache(
    api: TestClient, database: Database
) -> None:
    cmp = _create(api)
    assert api.get(f"{CMPS}/{cmp['id']}").json()["name"] == "reach"  # now cached
    # Another process (a job runner) renames it through the repository.
    with database.transaction() as session:
        repo.update_cmp(session, cmp_id=cmp["id"], expected_version=1, name="by runner")
    fresh = api.get(f"{CMPS}/{cmp['id']}").json()
    assert (fresh["name"], fresh["version"]) == ("by runner", 2)
    assert api.get(CMPS).json()["data"][0]["name"] == "by runner"


def test_query_spaces_keep_their_dimension(api: TestClient) -> None:
    _create(api, query=(0.1, 0.0))
    mismatch = api.post(CMPS, json=cmp_create_body(query=[0.1, 0.0, 1.0]))
    assert mismatch.status_code == 422
    assert mismatch.json()["errors"][0]["field"] == "query"
    other_space = cmp_create_body(query=[0.1, 0.0, 1.0], query_space="offset_duration")
    assert api.post(CMPS, json=other_space).status_code == 201


def test_trajectory_limits(api: TestClient) -> None:
    cmp = _create(api)
    too_fine = api.get(f"{CMPS}/{cmp['id']}/trajectory", params={"dt": 1e-6})
    assert too_fine.status_code == 422
    # tau / dt = 1e6 samples: refused by the sample cap, not by dt's own bounds (0, 1].
    assert too_fine.json()["errors"] == [
        {
            "field": "dt",
            "pointer": "/dt",
            "detail": f"gives more than {MAX_SAMPLES} samples for tau",
            "location": "query",
        }
    ]
    for dt in ("0", "-1", "nan", "inf"):
        assert api.get(f"{CMPS}/{cmp['id']}/trajectory", params={"dt": dt}).status_code == 422
    assert api.get(f"{CMPS}/999999/trajectory").status_code == 404
