"""POST/GET/PATCH/DELETE /api/v1/cmps and the trajectory, against the app on both backends."""

from __future__ import annotations

import numpy as np
from fastapi.testclient import TestClient

from db.engine import Database
from db.repository import cmps as repo
from server.api.schemas.cmps import MAX_SAMPLES
from server.learning.dmp import Dmp
from server.learning.kinematics import JOINT_MARGIN_RAD
from server.learning.robots import load_robot
from server.learning.workspace import check_movement
from tests.utils import cmp_create_body, demonstration_body, table_snapshot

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


def test_create_stores_the_start_posture(api: TestClient) -> None:
    """start_qpos: the IK posture of the fitted DMP's start. From home (to 0.1 mm) it is the
    home posture itself; 5 cm away, a posture that reaches it within 0.1 mm inside the joint
    ranges less their 0.05 rad margin."""
    robot = load_robot("coman_arm")
    at_home = _create(api)
    assert at_home["start_qpos"] == robot.home_qpos.tolist()
    start = robot.home_ee_position_m() + np.array([0.0, -0.05, 0.0])
    away = _create(api, demonstration=demonstration_body(start_m=start))
    q = np.array(away["start_qpos"])
    assert np.linalg.norm(robot.ee_position_m(q) - np.array(away["dmp"]["y0"])) < 1e-4  # m
    lo, hi = robot.model.jnt_range.T
    assert np.all(q >= lo + JOINT_MARGIN_RAD) and np.all(q <= hi - JOINT_MARGIN_RAD)
    assert api.get(f"{CMPS}/{away['id']}").json()["start_qpos"] == away["start_qpos"]


def test_create_refuses_a_start_or_path_the_arm_cannot_reach(
    api: TestClient, database: Database
) -> None:
    """A 422 naming ``demonstration``: the start (sample 0), or the demonstration's sample at
    the first sample of the DMP's path that fails, and why. Nothing is stored."""
    robot = load_robot("coman_arm")
    home = robot.home_ee_position_m()
    before = table_snapshot(database.engine)
    far = demonstration_body(start_m=home + np.array([1.0, 0.0, 0.0]))
    detail = _refused(api.post(CMPS, json=cmp_create_body(demonstration=far)))
    assert detail.startswith(
        "demonstration: coman_arm cannot reach the start of the movement: "
        "sample 0 (t = 0.000 s) at ("
    )
    assert "out of reach by" in detail
    beyond = demonstration_body(offset_m=(0.5, 0.0, 0.0))  # 50 cm forward: past the stretched arm
    body = cmp_create_body(demonstration=beyond)
    detail = _refused(api.post(CMPS, json=body))
    dmp = Dmp.fit(beyond["times"], beyond["positions"], n_basis=body["n_basis"])
    failure = check_movement(robot, dmp).failure
    assert failure is not None and failure.time_s is not None and failure.index > 0
    sample = int(np.argmin(np.abs(np.array(beyond["times"]) - failure.time_s)))
    assert detail.startswith(
        f"demonstration: coman_arm cannot follow the demonstration from its sample {sample} "
        f"(t = {beyond['times'][sample]:.3f} s) on: the DMP's path at sample {failure.index} "
    )
    assert "singular posture" in detail
    assert table_snapshot(database.engine) == before


def _refused(response) -> str:
    assert response.status_code == 422, response.text
    (error,) = response.json()["errors"]
    assert error["field"] == "demonstration"
    return str(response.json()["detail"])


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
