"""POST /api/v1/generalize: the estimate, the model cache per database version, persist, and
the 404/409/422 problems (on SQLite and PostgreSQL via the ``database`` fixture)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.models import CmpStatus, Provenance
from db.repository import cmps as repo
from db.repository.robots import ensure_robot
from server.learning.generalize import GOAL_OFFSET_2D, GprCache, GprModel
from tests.utils import circle_queries, synthetic_learned_cmp, table_snapshot

ROBOT = "coman_arm"
URL = "/api/v1/generalize"
#: Small bases keep the fits fast; the GPR itself is tested in tests/learning.
SHAPE = {"n_dmp_basis": 8, "n_tp_basis": 8}


@pytest.fixture
def client(api: TestClient) -> TestClient:
    """The shared app client with a fresh model cache (its fit_count starts at 0)."""
    api.app.state.gpr_cache = GprCache()  # type: ignore[attr-defined]
    return api


def exact_gains() -> dict:
    """The gains record of a TP learned on the exact engine with coman_arm's defaults."""
    from server.jobs.gains import gains_record
    from server.learning.params import learning_params
    from server.learning.robots import load_robot

    robot = load_robot(ROBOT)
    return gains_record(robot.gains["low"], learning_params(robot))


def seed(
    database: Database, queries, *, space: str = "goal_offset", gains=None, **shape
) -> list[int]:
    """Learned synthetic CMPs of coman_arm (4 joints) at ``queries``, through the repository,
    recorded as learned on the exact engine (``gains`` overrides the record)."""
    from server.learning.robots import load_robot

    robot = load_robot(ROBOT)
    ids = []
    with database.transaction() as session:
        ensure_robot(session, name=ROBOT, dof=robot.dof, joint_names=robot.joint_names)
        for k, query in enumerate(queries):
            record = repo.create_cmp(
                session,
                robot=ROBOT,
                name=f"learned {k}",
                cmp=synthetic_learned_cmp(query, **(shape or SHAPE)),
                query_space=space,
                provenance=Provenance.ZERO,
                status=CmpStatus.LEARNED,
                gains=exact_gains() if gains is None else gains,
                e_p=0.01,
                mean_error_m=1e-4,
            )
            ids.append(record.id)
    return ids


def fit_count(client: TestClient) -> int:
    return int(client.app.state.gpr_cache.fit_count)  # type: ignore[attr-defined]


def test_estimate_matches_the_in_process_model_and_is_cached(client, database) -> None:
    queries = circle_queries(8)
    ids = seed(database, queries)
    query = [0.05, 0.03]
    first = client.post(URL, json={"robot": ROBOT, "query": query})
    assert first.status_code == 200, first.text
    body = first.json()
    assert body["n_examples"] == 8 and body["query_space"] == "goal_offset" and body["id"] is None
    # The HTTP path loses nothing: same examples (in id order), same fit, same numbers.
    model = GprModel.fit([synthetic_learned_cmp(c, **SHAPE) for c in queries], GOAL_OFFSET_2D)
    expected = model.predict(query)
    assert expected.cmp.tp is not None
    np.testing.assert_allclose(body["tp"]["w"], expected.cmp.tp.w, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(body["dmp"]["w"], expected.cmp.dmp.w, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(body["std"]["tp"]["w"], expected.std.tp_w, rtol=1e-9, atol=1e-12)
    assert math.isclose(body["std_scalar"], expected.std_scalar, rel_tol=1e-9)
    assert set(body) >= {"dmp", "tp", "std", "std_scalar", "n_examples"}

    # At a learned query the estimate is that CMP: std_scalar at the noise floor.
    at_example = client.post(URL, json={"robot": ROBOT, "query": queries[0].tolist()}).json()
    truth = synthetic_learned_cmp(queries[0], **SHAPE)
    assert truth.tp is not None
    tp_err_nm = np.abs(np.array(at_example["tp"]["w"]) - truth.tp.w).max()
    assert tp_err_nm < 0.05  # 50 mN m of weights up to 3 N m
    assert at_example["std_scalar"] < 0.01  # ~1e-3 measured in tests/learning
    for _ in range(5):
        assert client.post(URL, json={"robot": ROBOT, "query": query}).status_code == 200
    assert fit_count(client) == 1  # 7 queries, one fit

    # An untrained CMP is no example: same model. A new learned one: one refit.
    with database.transaction() as session:
        repo.create_cmp(
            session,
            robot=ROBOT,
            name="untrained",
            cmp=synthetic_learned_cmp([0.0, 0.0], **SHAPE),
            query_space="goal_offset",
            provenance=Provenance.ZERO,
        )
    assert client.post(URL, json={"robot": ROBOT, "query": query}).json()["n_examples"] == 8
    assert fit_count(client) == 1
    seed(database, [[0.0, 0.0]])
    assert client.post(URL, json={"robot": ROBOT, "query": query}).json()["n_examples"] == 9
    assert client.post(URL, json={"robot": ROBOT, "query": query}).status_code == 200
    assert fit_count(client) == 2

    # A relearned TP (version bump) and a deletion each refit once.
    with database.transaction() as session:
        record = repo.get_cmp(session, cmp_id=ids[3])
        tp = synthetic_learned_cmp([0.01, 0.02], **SHAPE).tp
        assert tp is not None
        repo.set_learned_state(
            session,
            cmp_id=ids[3],
            expected_version=record.version,
            tp=tp,
            gains=exact_gains(),
            e_p=0.005,
            mean_error_m=5e-5,
            status=CmpStatus.LEARNED,
        )
    client.post(URL, json={"robot": ROBOT, "query": query}).raise_for_status()
    assert fit_count(client) == 3
    with database.transaction() as session:
        repo.delete_cmp(session, cmp_id=ids[5])
    assert client.post(URL, json={"robot": ROBOT, "query": query}).json()["n_examples"] == 8
    assert fit_count(client) == 4


def test_tps_of_another_controller_are_never_mixed_in(client, database) -> None:
    """TPs learned on the former rollout engine (no ``engine`` in their record) or under
    other impedance gains do not enter the model; with only those, generalize is a 409."""
    legacy = {"kp_n_per_m": 500.0, "kd_ns_per_m": 40.0, "kn_nms_per_rad": 1.0}
    stiffer = {**exact_gains(), "kp_n_per_m": 7500.0}
    seed(database, circle_queries(4), gains=legacy)
    response = client.post(URL, json={"robot": ROBOT, "query": [0.0, 0.0]})
    assert response.status_code == 409, response.text
    assert "exact engine" in response.json()["detail"]
    seed(database, circle_queries(3, radius_m=0.1), gains=stiffer)
    seed(database, circle_queries(5))
    body = client.post(URL, json={"robot": ROBOT, "query": [0.0, 0.0]}).json()
    assert body["n_examples"] == 5  # only the five exact ones with the low preset's gains


def test_persisted_estimate_round_trips_as_an_untrained_generalized_cmp(client, database) -> None:
    seed(database, circle_queries(8))
    query = [0.12, -0.04]
    response = client.post(
        URL, json={"robot": ROBOT, "query": query, "persist": True, "name": "between"}
    )
    assert response.status_code == 201, response.text
    body = response.json()
    assert response.headers["Location"] == f"/api/v1/cmps/{body['id']}"
    stored = client.get(f"/api/v1/cmps/{body['id']}").json()
    assert stored["status"] == "untrained" and stored["provenance"] == "generalized"
    assert stored["name"] == "between" and stored["query_space"] == "goal_offset"
    assert stored["query"] == query
    # Floats go through the DB as shortest round-trip decimals: bit-exact.
    assert stored["tp"] == body["tp"] and stored["dmp"] == body["dmp"]
    assert stored["metadata"]["n_examples"] == 8
    assert stored["metadata"]["std_scalar"] == body["std_scalar"]
    # The untrained estimate is no example of the next query: no refit.
    client.post(URL, json={"robot": ROBOT, "query": query}).raise_for_status()
    assert fit_count(client) == 1


def test_query_space_defaults_to_the_one_matching_the_dimension(client, database) -> None:
    seed(database, circle_queries(8))
    seed(database, [[*c, 1.0, 0.0] for c in circle_queries(6)], space="goal_duration_payload")
    two_d = client.post(URL, json={"robot": ROBOT, "query": [0.0, 0.1]}).json()
    four_d = client.post(URL, json={"robot": ROBOT, "query": [0.0, 0.1, 1.0, 0.0]}).json()
    assert (two_d["query_space"], two_d["n_examples"]) == ("goal_offset", 8)
    assert (four_d["query_space"], four_d["n_examples"]) == ("goal_duration_payload", 6)
    assert fit_count(client) == 2  # one model per space
    three_d = problem(client.post(URL, json={"robot": ROBOT, "query": [0.0, 0.1, 1.0]}), 422)
    assert field_of(three_d) == "query" and "goal_duration_payload (4-D)" in three_d["detail"]


def problem(response, status: int) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"].startswith("application/problem+json")
    body: dict = response.json()
    assert body["status"] == status
    return body


def field_of(body: dict) -> str:
    return str(body["errors"][0]["field"])


def test_empty_database_is_a_conflict(client, database) -> None:
    before = table_snapshot(database.engine)
    body = problem(client.post(URL, json={"robot": ROBOT, "query": [0.1, 0.0]}), 409)
    assert "no learned CMPs" in body["detail"] and ROBOT in body["detail"]
    persist = {"robot": ROBOT, "query": [0.1, 0.0], "persist": True}
    problem(client.post(URL, json=persist), 409)
    assert table_snapshot(database.engine) == before


def test_bad_requests_name_the_field_and_change_nothing(client, database) -> None:
    seed(database, circle_queries(8))
    with database.transaction() as session:  # a space with an untrained CMP only
        repo.create_cmp(
            session,
            robot=ROBOT,
            name="untrained 3-D",
            cmp=synthetic_learned_cmp([0.0, 0.1, 1.0], **SHAPE),
            query_space="goal_offset_z",
            provenance=Provenance.ZERO,
        )
    before = table_snapshot(database.engine)
    ok = {"robot": ROBOT, "query": [0.1, 0.0], "persist": True}
    cases = [
        ({**ok, "query": [0.1, 0.0, 0.0]}, 422, "query"),  # 3-D into the only learned space
        ({**ok, "query": [0.1, 0.0, 0.0], "query_space": "goal_offset"}, 422, "query"),
        ({**ok, "query": []}, 422, "query"),
        ({**ok, "query_space": "no_such_space"}, 422, "query_space"),
        ({**ok, "query_space": "Bad Name"}, 422, "query_space"),
        ({**ok, "persist": "maybe"}, 422, "persist"),
        ({**ok, "extra": 1}, 422, "extra"),
        ({k: v for k, v in ok.items() if k != "query"}, 422, "query"),
    ]
    for request, status, field in cases:
        assert field_of(problem(client.post(URL, json=request), status)) == field, request
    # JSON has no NaN; Python's parser reads the literal, the schema must refuse it.
    nan_body = '{"robot": "coman_arm", "query": [NaN, 0.0], "persist": true}'
    nan = client.post(URL, content=nan_body, headers={"content-type": "application/json"})
    assert field_of(problem(nan, 422)) == "query.0"
    unknown = problem(client.post(URL, json={**ok, "robot": "no_such_robot"}), 422)
    assert "no_such_robot" in unknown["detail"] and field_of(unknown) == "robot"
    untrained_only = {**ok, "query": [0.0, 0.1, 0.0], "query_space": "goal_offset_z"}
    assert "goal_offset_z" in problem(client.post(URL, json=untrained_only), 409)["detail"]
    assert table_snapshot(database.engine) == before
    assert fit_count(client) == 0  # every case was refused before fitting


def test_ambiguous_space_and_unmergeable_examples(client, database) -> None:
    seed(database, circle_queries(6))
    seed(database, circle_queries(6), space="goal_offset_b")
    body = problem(client.post(URL, json={"robot": ROBOT, "query": [0.1, 0.0]}), 422)
    assert field_of(body) == "query_space" and "goal_offset_b" in body["detail"]
    # Examples with different basis counts cannot be regressed together: 409 naming the CMP.
    (odd,) = seed(database, [[0.0, 0.0]], space="goal_offset_b", n_dmp_basis=9, n_tp_basis=8)
    request = {"robot": ROBOT, "query": [0.1, 0.0], "query_space": "goal_offset_b"}
    conflict = problem(client.post(URL, json=request), 409)
    assert f"CMP {odd}" in conflict["detail"] and "dmp.w" in conflict["detail"]
    assert fit_count(client) == 0
