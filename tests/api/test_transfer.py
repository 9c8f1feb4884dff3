"""Export -> import -> export reproduces every float bit for bit (format schema_version 1)."""

from __future__ import annotations

import json
import math
import re

import numpy as np
from fastapi.testclient import TestClient

from db.engine import Database
from db.models import CmpStatus
from db.repository import cmp_queries as queries
from db.repository import cmps as repo
from server.learning.robots import load_robot
from server.learning.tp import TorquePrimitive
from tests.utils import cmp_create_body, demonstration_body

CMPS = "/api/v1/cmps"


def _learned_cmp(api: TestClient, database: Database) -> int:
    body = cmp_create_body(metadata={"note": "ü ✓", "n": [1, 2]})
    cmp_id = api.post(CMPS, json=body).json()["id"]
    rng = np.random.default_rng(7)
    # Magnitudes from 1e-30 up to ~30 N m: an import refuses > 10x a motor's limit.
    w = rng.normal(size=(4, 12)) * 10.0 ** rng.integers(-30, 2, size=(4, 12))
    w[0, :5] = [0.1, 1.0 / 3.0, 5e-324, -0.0, math.pi]  # decimal-unfriendly values
    with database.transaction() as session:
        repo.set_learned_state(
            session,
            cmp_id=cmp_id,
            expected_version=1,
            tp=TorquePrimitive(w=w, tau_s=1.0),
            gains={"kp_n_per_m": 500.0, "kd_ns_per_m": 40.0},
            e_p=0.1 + 0.2,
            mean_error_m=1e-4 / 3.0,
            status=CmpStatus.LEARNED,
        )
    return int(cmp_id)


def _floats(document) -> list[float]:
    """Every float of a JSON document, in order, as exact bit patterns (float.hex)."""
    if isinstance(document, dict):
        return [x for key in sorted(document) for x in _floats(document[key])]
    if isinstance(document, list):
        return [x for item in document for x in _floats(item)]
    return [float(document).hex()] if isinstance(document, float) else []


def test_export_import_round_trip_is_exact(api: TestClient, database: Database) -> None:
    cmp_id = _learned_cmp(api, database)
    exported = api.get(f"{CMPS}/{cmp_id}/export")
    assert exported.headers["content-disposition"] == f'attachment; filename="cmp-{cmp_id}.json"'
    document = exported.json()
    assert document["schema_version"] == 1 and set(document["dmp"]) >= {"w", "y0", "g", "tau_s"}
    # The file holds exactly what the database holds.
    with database.read() as session:
        stored = repo.cmp_value(queries.get_cmp(session, cmp_id=cmp_id))
    assert stored.tp is not None
    assert np.array(document["tp"]["w"]).tobytes() == stored.tp.w.tobytes()
    assert document["e_p"] == 0.1 + 0.2
    # Through a file on disk and back in.
    text = json.dumps(document)
    headers = {"content-type": "application/json"}
    imported = api.post(f"{CMPS}/import", content=text, headers=headers)
    assert imported.status_code == 201, imported.text
    new = imported.json()
    assert new["id"] != cmp_id and new["version"] == 1 and new["provenance"] == "imported"
    again = api.get(f"{CMPS}/{new['id']}/export").json()
    assert {key for key in document if document[key] != again[key]} == {"provenance"}
    assert _floats(again) == _floats(document)  # bit for bit, -0.0 and 5e-324 included
    assert again["metadata"] == {"note": "ü ✓", "n": [1, 2]}


def test_an_import_without_a_start_posture_gets_one(api: TestClient, database: Database) -> None:
    """start_qpos is optional on import (files written before it existed): computed from the
    DMP's start, the posture POST /cmps stores; one that misses the start is refused."""
    start = load_robot("coman_arm").home_ee_position_m() + np.array([0.03, 0.0, 0.0])
    body = cmp_create_body(demonstration=demonstration_body(start_m=start))
    created = api.post(CMPS, json=body).json()
    document = api.get(f"{CMPS}/{created['id']}/export").json()
    assert document["start_qpos"] == created["start_qpos"] is not None
    without = {key: value for key, value in document.items() if key != "start_qpos"}
    imported = api.post(f"{CMPS}/import", json=without)
    assert imported.status_code == 201, imported.text
    assert imported.json()["start_qpos"] == created["start_qpos"]  # deterministic IK
    assert api.post(f"{CMPS}/import", json={**document, "start_qpos": None}).status_code == 201
    home = load_robot("coman_arm").home_qpos.tolist()  # 3 cm from this movement's start
    response = api.post(f"{CMPS}/import", json={**document, "start_qpos": home})
    assert response.status_code == 422
    error = response.json()["errors"][0]
    assert error["field"] == "start_qpos"
    gap = re.search(r"puts the end effector (\d+\.\d+) mm from the DMP's start y0", error["detail"])
    assert gap is not None and abs(float(gap.group(1)) - 30.0) < 0.05  # mm (measured 30.01)
    assert api.get(CMPS).json()["count"] == 3
    # A start the arm cannot reach is stored as it was exported, without a start posture;
    # a job on it is refused, naming its first sample and why.
    far = {**without, "dmp": {**document["dmp"], "y0": [1.2, 0.0, 0.0]}}
    imported = api.post(f"{CMPS}/import", json=far)
    assert imported.status_code == 201, imported.text
    assert imported.json()["start_qpos"] is None
    job = api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": imported.json()["id"]})
    assert job.status_code == 422 and job.json()["errors"][0]["field"] == "cmp_id"
    assert "start posture: sample 0 (t = 0.000 s) at (1.2000, 0.0000, 0.0000) m" in job.text


def test_import_refuses_what_the_robot_cannot_use(api: TestClient, database: Database) -> None:
    document = api.get(f"{CMPS}/{_learned_cmp(api, database)}/export").json()
    three_joints = {**document, "tp": {**document["tp"], "w": document["tp"]["w"][:3]}}
    response = api.post(f"{CMPS}/import", json=three_joints)
    assert response.status_code == 422
    assert response.json()["errors"][0]["field"] == "tp.w"  # coman_arm has 4 joints
    learned_without_tp = {**document, "tp": None}
    response = api.post(f"{CMPS}/import", json=learned_without_tp)
    assert response.status_code == 422 and response.json()["errors"][0]["field"] == "tp"
    assert api.get(CMPS).json()["count"] == 1
