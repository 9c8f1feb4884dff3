"""POST /robots (a zip of an MJCF and its mesh), GET /robots, learning with the registered
robot through the API (the embedded workers load it from the database), DELETE /robots."""

from __future__ import annotations

import base64
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.learning.demos import min_jerk_demo
from server.learning.robots.bundle import ModelBundle
from tests.robot_models import HAND_OBJ, HOME, TINY_ARM, tiny_arm_zip, zip_of

ROBOTS = "/api/v1/robots"


def _body(name: str = "tiny", data: bytes | None = None, **extra: Any) -> dict[str, Any]:
    body = {
        "name": name,
        "model_zip": base64.b64encode(tiny_arm_zip() if data is None else data).decode(),
        "ee_site": "tool",
        "home_qpos": list(HOME),
    }
    return {**body, **extra}


def _register(api: TestClient, **extra: Any) -> dict[str, Any]:
    response = api.post(ROBOTS, json=_body(**extra))
    assert response.status_code == 201, response.text
    return response.json()


def _problem(response) -> str:
    assert response.headers["content-type"] == "application/problem+json"
    return str(response.json()["detail"])


def test_register_then_list_then_delete(api: TestClient) -> None:
    robot = _register(api)
    assert robot["source"] == "mjcf" and robot["dof"] == 4
    assert robot["model_sha256"] == ModelBundle.from_zip(tiny_arm_zip()).sha256
    assert robot["torque_limits"] == [40.0, 40.0, 25.0, 8.0]  # 2 forceranges, 2 motors
    assert robot["home_qpos"] == list(HOME) and robot["timestep"] == 0.001
    assert set(robot["default_gains"]) == {"low", "stiff"}
    assert robot["learning_rate"] == {"default": 0.6, "paper": 0.4}
    assert any("position servo" in note for note in robot["conversion"])
    listed = {r["name"]: r for r in api.get(ROBOTS).json()["data"]}
    assert listed["tiny"] == robot
    assert (
        listed["coman_arm"]["source"] == "built-in"
        and len(listed["coman_arm"]["model_sha256"]) == 64
    )
    assert api.get(f"{ROBOTS}/tiny").json() == robot
    assert api.delete(f"{ROBOTS}/tiny").status_code == 204
    assert api.get(f"{ROBOTS}/tiny").status_code == 404
    assert "tiny" not in {r["name"] for r in api.get(ROBOTS).json()["data"]}


def test_gains_given_override_the_rule(api: TestClient) -> None:
    robot = _register(api, gains={"low": {"kp_n_per_m": 321.0}, "learning_rate": {"default": 0.5}})
    assert robot["default_gains"]["low"]["kp_n_per_m"] == 321.0
    assert robot["learning_rate"]["default"] == 0.5
    bad = api.post(ROBOTS, json=_body("tiny2", gains={"low": {"kp": 1.0}}))
    assert bad.status_code == 422 and "gains.low.kp: unknown gain" in _problem(bad)


def test_bad_models_are_422_naming_the_reason(api: TestClient) -> None:
    cases = {
        "not a zip file": base64.b64encode(b"no zip here").decode(),
        "'meshes/hand.obj' is missing from the zip": base64.b64encode(
            zip_of({"tiny_arm.xml": TINY_ARM})
        ).decode(),
        "path traversal": base64.b64encode(
            zip_of({"../tiny_arm.xml": TINY_ARM, "meshes/hand.obj": HAND_OBJ})
        ).decode(),
    }
    for message, data in cases.items():
        response = api.post(ROBOTS, json={**_body(), "model_zip": data})
        assert response.status_code == 422, response.text
        assert message in _problem(response)
    unknown = api.post(ROBOTS, json=_body(ee_site="nose"))
    assert unknown.status_code == 422 and "no site 'nose'" in _problem(unknown)
    outside = api.post(ROBOTS, json=_body(home_qpos=[0.3, 0.2, 3.0, 0.3]))
    assert outside.status_code == 422 and "outside its range" in _problem(outside)
    both = api.post(ROBOTS, json=_body(ee_body="hand"))
    assert both.status_code == 422 and "exactly one of ee_body and ee_site" in _problem(both)
    built_in = api.post(ROBOTS, json=_body("coman_arm"))
    assert built_in.status_code == 422 and "is a built-in robot" in _problem(built_in)
    assert api.get(ROBOTS).json()["count"] == len(api.get(ROBOTS).json()["data"])
    assert "tiny" not in {r["name"] for r in api.get(ROBOTS).json()["data"]}  # nothing stored


def test_a_name_is_registered_once_and_built_ins_stay(api: TestClient) -> None:
    _register(api)
    again = api.post(ROBOTS, json=_body())
    assert again.status_code == 409 and "exists already" in _problem(again)
    refused = api.delete(f"{ROBOTS}/coman_arm")
    assert refused.status_code == 409 and "built-in" in _problem(refused)
    assert api.delete(f"{ROBOTS}/nobody").status_code == 404


def _demonstration(home: list[float], offset_m: tuple[float, float, float], duration_s: float):
    start = np.asarray(home)
    times, positions = min_jerk_demo(start, start + np.asarray(offset_m), duration_s, 200.0)
    return {"times": times.tolist(), "positions": positions.tolist()}


def _wait(api: TestClient, job_id: int, timeout_s: float = 120.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = api.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s")


@pytest.mark.slow  # a job learned: not in make test-fast
def test_learn_with_a_registered_robot_and_delete_it_only_when_unused(api: TestClient) -> None:
    robot = _register(api)
    demo = _demonstration(robot["home_ee_position"], (0.06, 0.04, 0.0), 1.0)
    body = {"robot": "tiny", "name": "reach", "query": [0.06, 0.04], "query_space": "goal_offset"}
    created = api.post("/api/v1/cmps", json={**body, "demonstration": demo})
    assert created.status_code == 201, created.text
    cmp_id = created.json()["id"]
    in_use = api.delete(f"{ROBOTS}/tiny")
    assert in_use.status_code == 409 and "used by 1 CMP(s)" in _problem(in_use)
    accepted = api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": cmp_id})
    assert accepted.status_code == 202, accepted.text
    job = _wait(api, accepted.json()["id"])
    assert job["status"] == "succeeded", job
    cmp = api.get(f"/api/v1/cmps/{cmp_id}").json()
    assert cmp["status"] == "learned" and cmp["mean_error_m"] < 1e-3  # e_c: 1 mm mean
    # the model it was learned on, and the gains of the rule
    assert cmp["gains"]["model_sha256"] == robot["model_sha256"]
    assert cmp["gains"]["kp_n_per_m"] == robot["default_gains"]["low"]["kp_n_per_m"]
    assert cmp["gains"]["learning_alpha_t"] == 0.6 * cmp["gains"]["kp_n_per_m"]
    assert api.delete(f"/api/v1/cmps/{cmp_id}").status_code == 204
    assert api.delete(f"{ROBOTS}/tiny").status_code == 204


def test_a_robot_body_may_exceed_the_body_limit_up_to_the_model_limit(tmp_path) -> None:
    from server.api.main import create_app
    from server.settings import Settings

    url = f"sqlite:///{tmp_path / 'limits.sqlite3'}"
    settings = Settings(
        database_url=url, viewer_port=0, job_runner="none", max_body_bytes=1000,
        max_model_bytes=100_000,
    )  # fmt: skip
    body = _body()
    assert len(str(body)) > 1000  # over the general limit: a robot's zip is allowed more
    with TestClient(create_app(settings)) as client:
        assert client.post(ROBOTS, json=body).status_code == 201
        cmp = client.post("/api/v1/cmps", json={"padding": "x" * 2000})
        assert cmp.status_code == 413  # every other route keeps the general limit
        huge = client.post(ROBOTS, json={**_body("big"), "padding": "x" * 200_000})
        assert huge.status_code == 413 and "100000 bytes" in _problem(huge)
