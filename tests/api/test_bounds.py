"""Finite but absurd input (ids past 64 bits, durations of 1e300 s...): a 422 naming the
field, never a 500, and nothing stored."""

from __future__ import annotations

import copy

import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from tests.utils import cmp_create_body, table_snapshot

CMPS = "/api/v1/cmps"
JOBS = "/api/v1/jobs"
PAST_INT64 = 2**63


def _field_of_422(response) -> tuple[str, str]:
    assert response.status_code == 422, response.text
    (error,) = response.json()["errors"]
    return error["field"], error["location"]


@pytest.mark.parametrize(
    ("path", "field", "location"),
    [
        (f"{CMPS}/{PAST_INT64}", "cmp_id", "path"),
        (f"{CMPS}/{PAST_INT64}/trajectory", "cmp_id", "path"),
        (f"{CMPS}?offset={PAST_INT64}", "offset", "query"),
        (f"{JOBS}/{PAST_INT64}", "job_id", "path"),
        (f"{JOBS}?offset={PAST_INT64}", "offset", "query"),
    ],
)
def test_ids_past_64_bits_are_422(api: TestClient, path: str, field: str, location: str) -> None:
    assert _field_of_422(api.get(path)) == (field, location)


def _scaled_demo(key: str, factor: float) -> dict:
    body = cmp_create_body()
    demo = body["demonstration"]
    if key == "times":
        demo["times"] = [t * factor for t in demo["times"]]
    else:
        demo["positions"] = [[p * factor for p in row] for row in demo["positions"]]
    return body


@pytest.mark.parametrize(
    ("body", "field"),
    [
        (_scaled_demo("times", 1e300), "demonstration.times"),  # was a 500 (OverflowError)
        (_scaled_demo("times", 1e-300), "demonstration.times"),  # named dmp.w before
        (_scaled_demo("positions", 1e305), "demonstration.positions"),
        (cmp_create_body(query=(1e308, 0.0)), "query"),
    ],
)
def test_create_refuses_absurd_magnitudes(
    api: TestClient, database: Database, body: dict, field: str
) -> None:
    before = table_snapshot(database.engine)
    assert _field_of_422(api.post(CMPS, json=body)) == (field, "body")
    assert table_snapshot(database.engine) == before


def _exported(api: TestClient) -> dict:
    cmp_id = api.post(CMPS, json=cmp_create_body()).json()["id"]
    return api.get(f"{CMPS}/{cmp_id}/export").json()


def _edit(document: dict, path: str, value) -> dict:
    edited = copy.deepcopy(document)
    *parents, last = path.split(".")
    target = edited
    for key in parents:
        target = target[key]
    target[last] = value
    return edited


@pytest.mark.parametrize(
    ("path", "value", "field"),
    [
        ("dmp.alpha_x", 1e300, "dmp.alpha_x"),  # its trajectory came back as nulls
        ("dmp.alpha_z", 1e6, "dmp.alpha_z"),
        ("dmp.tau_s", 1e-300, "dmp.tau_s"),
        ("dmp.w", [[1e300] * 20] * 3, "dmp.w"),
        ("dmp.g", [1e3, 0.0, 0.0], "dmp.g"),
        ("tp", {"w": [[1e308] * 5] * 4, "tau_s": 1.0, "alpha_s": 3.0}, "tp.w"),
        # 600 N m on a shoulder of 55 N m: over 10x the motor limit
        ("tp", {"w": [[600.0] * 5] + [[0.0] * 5] * 3, "tau_s": 1.0, "alpha_s": 3.0}, "tp.w"),
        ("gains", {"kp_n_per_m": -5.0}, "gains.kp_n_per_m"),
        ("gains", {"kp": 500.0}, "gains.kp"),
    ],
)
def test_import_refuses_parameters_no_robot_could_run(
    api: TestClient, database: Database, path: str, value, field: str
) -> None:
    document = _exported(api)
    before = table_snapshot(database.engine)
    response = api.post(f"{CMPS}/import", json=_edit(document, path, value))
    assert _field_of_422(response) == (field, "body")
    assert table_snapshot(database.engine) == before


def test_import_keeps_a_tp_within_the_motor_limits(api: TestClient) -> None:
    # 500 N m on the 55 N m shoulder is within 10x: bounds refuse nonsense, not strong TPs.
    tp = {"w": [[500.0] * 5] + [[0.0] * 5] * 3, "tau_s": 1.0, "alpha_s": 3.0}
    document = _edit(_exported(api), "tp", tp)
    response = api.post(f"{CMPS}/import", json={**document, "gains": {"kp_n_per_m": 500.0}})
    assert response.status_code == 201, response.text


@pytest.mark.parametrize(
    ("queries", "detail"),
    [
        ([[1e308, 0.0]], "beyond"),
        ([[3.0, 0.0]], "goal offset 3 m is beyond 2 m"),
        ([[0.1, 0.0, -1.0, 0.0]], "duration"),
        ([[0.1, 0.0, 1.0, 0.5], [0.1, 0.0, 1.0, 80.0]], "payload"),
    ],
)
def test_expand_queries_are_checked_before_the_job_is_queued(
    api: TestClient, database: Database, queries: list, detail: str
) -> None:
    before = table_snapshot(database.engine)
    response = api.post(JOBS, json={"type": "expand", "robot": "coman_arm", "queries": queries})
    field, location = _field_of_422(response)
    assert (field, location) == (f"queries.{len(queries) - 1}", "body")
    assert response.json()["errors"][0]["pointer"] == f"/queries/{len(queries) - 1}"
    assert detail in response.json()["detail"]
    assert table_snapshot(database.engine) == before
