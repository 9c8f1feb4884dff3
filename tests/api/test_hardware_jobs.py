"""Hardware jobs through the API (issue 24), with logs written here rather than run: a job
waits for a claim, takes one log per sequence number (a retry stores nothing twice), refuses
bad logs with a 422 naming the field and never stores NaN, stops by eq. 14 and the fixed-TP
check, and a silent robot's job is interrupted and resumable."""

from __future__ import annotations

import json
import math
import time
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from db.engine import Database
from db.repository.jobs import count_iterations
from server.services import hardware as hardware_service
from server.services.hardware import interrupt_silent
from tests.utils import cmp_create_body, hardware_log

JOBS = "/api/v1/jobs"


def _job(api: TestClient, **options: Any) -> int:
    cmp_id = api.post("/api/v1/cmps", json=cmp_create_body()).json()["id"]
    response = api.post(JOBS, json={"type": "hardware", "cmp_id": cmp_id, **options})
    assert response.status_code == 202, response.text
    assert response.json()["status"] == "waiting"
    return int(response.json()["id"])


def _claim(api: TestClient, job_id: int) -> str:
    response = api.post(f"{JOBS}/{job_id}/claim", json={"client": "arm-1"})
    assert response.status_code == 200, response.text
    return str(response.json()["claim"])


def _next(api: TestClient, job_id: int, claim: str) -> dict[str, Any]:
    response = api.post(f"{JOBS}/{job_id}/executions/next", json={"claim": claim})
    assert response.status_code == 200, response.text
    return dict(response.json())


def _log(spec: dict[str, Any], claim: str, error_m: float, **extra: Any) -> dict[str, Any]:
    """A log of ``spec``'s L steps whose every step is ``error_m`` off p_d (along x)."""
    p_d = np.tile([0.3, 0.0, 0.2], (spec["n_steps"], 1))
    w_end = (np.asarray(spec["w"]) + 0.5).tolist()
    return hardware_log(spec, claim, p_d, error_m, w_end, **extra)


def _post(api: TestClient, job_id: int, body: dict[str, Any]) -> Any:
    # json.dumps writes NaN and Infinity as JavaScript's literals, which Python's parser reads
    content = json.dumps(body)
    headers = {"content-type": "application/json"}
    return api.post(f"{JOBS}/{job_id}/executions", content=content, headers=headers)


def test_a_job_waits_for_one_claim(api: TestClient) -> None:
    job_id = _job(api)
    assert api.get(f"{JOBS}/{job_id}").json()["status"] == "waiting"
    claim = _claim(api, job_id)
    assert api.get(f"{JOBS}/{job_id}").json()["status"] == "running"
    again = api.post(f"{JOBS}/{job_id}/claim", json={"client": "arm-2"})
    assert again.status_code == 409  # one robot per job
    stranger = api.post(f"{JOBS}/{job_id}/executions/next", json={"claim": "x" * 32})
    assert stranger.status_code == 403
    spec = _next(api, job_id, claim)
    assert (spec["sequence"], spec["learn"], spec["mode"]) == (0, True, "on_robot")
    assert spec["e_c"] == pytest.approx(spec["n_steps"] * 1e-3)  # the default: 1 mm per step
    assert spec["cmp"]["robot"] == "coman_arm"


def test_a_retried_post_stores_nothing_twice(api: TestClient, database: Database) -> None:
    job_id = _job(api)
    claim = _claim(api, job_id)
    body = _log(_next(api, job_id, claim), claim, error_m=0.01)
    first = _post(api, job_id, body)
    assert first.status_code == 200 and first.json()["stored"] is True
    retry = _post(api, job_id, body)
    assert retry.status_code == 200, retry.text
    assert retry.json() == {**first.json(), "stored": False}
    with database.read() as session:
        assert count_iterations(session, job_id=job_id) == 1
    other = _post(api, job_id, _log({**_next(api, job_id, claim), "sequence": 0}, claim, 0.02))
    assert other.status_code == 409  # sequence 0 holds another log
    ahead = _post(api, job_id, {**body, "sequence": 5})
    assert ahead.status_code == 409
    row = api.get(f"{JOBS}/{job_id}/iterations").json()["data"][0]
    assert row["mean_error_m"] == pytest.approx(0.01, rel=1e-9)  # 10 mm at every step


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"p_m": "nan"}, "p_m"),
        ({"e_p": math.inf}, "e_p"),
        ({"w_end": "nan"}, "w_end"),
        ({"times_s": "short"}, "times_s"),
        ({"e_p": 123.0}, "e_p"),
        ({"q": "wrong shape"}, "q"),
    ],
)
def test_a_bad_log_is_a_422_naming_the_field(
    api: TestClient, database: Database, change: dict[str, Any], field: str
) -> None:
    job_id = _job(api)
    claim = _claim(api, job_id)
    body = _log(_next(api, job_id, claim), claim, error_m=0.01)
    key, how = next(iter(change.items()))
    if how == "nan":
        body[key][1][0] = math.nan  # sent as the JSON literal NaN
    elif how == "short":
        body[key] = body[key][:-1]
    elif how == "wrong shape":
        body[key] = [[0.0, 0.0]] * len(body["times_s"])
    else:
        body[key] = how
    response = _post(api, job_id, body)
    assert response.status_code == 422, response.text
    assert response.json()["errors"][0]["field"].split(".")[0] == field
    with database.read() as session:
        assert count_iterations(session, job_id=job_id) == 0  # NaN is never stored


def test_a_failed_check_sets_when_the_job_checks_again(api: TestClient) -> None:
    """The service reads the stored executions' learned flags (server.learning.check_rule):
    a check at 1.27 mm after a learning run at 1.34 mm (ratio 0.95) leaves a learning run at
    1.22 mm learning on (predicted 1.16 mm; the 1.5 e_c rule checked it) and 0.94 mm checked."""
    job_id = _job(api)
    claim = _claim(api, job_id)
    for error_m, learn_next in ((2e-3, True), (1.34e-3, False), (1.27e-3, True), (1.22e-3, True)):
        spec = _next(api, job_id, claim)
        reply = _post(api, job_id, _log(spec, claim, error_m=error_m)).json()
        assert (reply["learn_next"], reply["status"]) == (learn_next, "running"), error_m
    spec = _next(api, job_id, claim)
    assert not _post(api, job_id, _log(spec, claim, error_m=0.94e-3)).json()["learn_next"]


def test_learning_stops_at_a_fixed_tp_check_and_stores_the_cmp(api: TestClient) -> None:
    job_id = _job(api)
    claim = _claim(api, job_id)
    spec = _next(api, job_id, claim)
    reply = _post(api, job_id, _log(spec, claim, error_m=2e-3)).json()
    assert (reply["learn_next"], reply["status"]) == (True, "running")  # 2x e_c: learn on
    spec = _next(api, job_id, claim)
    reply = _post(api, job_id, _log(spec, claim, error_m=0.9e-3)).json()
    assert reply["learn_next"] is False  # within 1.5 e_c while learning: check the TP
    check = _next(api, job_id, claim)
    assert check["learn"] is False
    assert check["w"] == _log(spec, claim, 0.0)["w_end"]  # the end TP of the last learning run
    reply = _post(api, job_id, _log(check, claim, error_m=0.5e-3)).json()
    assert (reply["status"], reply["done"]) == ("succeeded", True)
    job = api.get(f"{JOBS}/{job_id}").json()
    assert job["iterations_done"] == 3
    cmp = api.get(f"/api/v1/cmps/{job['result_cmp_ids'][0]}").json()
    assert cmp["provenance"] == "learned_on_hardware"
    assert cmp["metadata"]["learned_on_hardware"]["client"].endswith("/arm-1")
    assert cmp["tp"]["w"] == check["w"]  # the TP whose fixed execution met e_c
    assert _next(api, job_id, claim)["done"] is True


def test_a_silent_robot_leaves_the_job_interrupted_and_resumable(
    api: TestClient, database: Database
) -> None:
    job_id = _job(api)
    claim = _claim(api, job_id)
    _post(api, job_id, _log(_next(api, job_id, claim), claim, error_m=0.01))
    assert interrupt_silent(database, timeout_s=1e-9) == [job_id]
    assert api.get(f"{JOBS}/{job_id}").json()["status"] == "interrupted"
    resumed = api.post(f"{JOBS}/{job_id}/resume")
    assert resumed.status_code == 202 and resumed.json()["status"] == "waiting"
    old = api.post(f"{JOBS}/{job_id}/executions/next", json={"claim": claim})
    assert old.status_code == 403  # the silent client's claim no longer holds it
    spec = _next(api, job_id, _claim(api, job_id))
    # the new client starts where the lost one stood: the weights and eq. 11's covariance
    assert (spec["sequence"], spec["learn"]) == (1, True)
    assert spec["w"] == (np.zeros_like(spec["w"]) + 0.5).tolist()
    assert max(spec["covariance"]) < 1.0  # one learning execution shrank P from P_0 = 1


def test_a_slow_reply_does_not_count_as_the_robots_silence(
    api: TestClient, database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The robot waits for the reply to its log: its silence counts from that reply. Before,
    # a request that took longer than the timeout left the time it arrived, and the watch
    # interrupted a job whose robot was waiting (a CI run under load: a 3.2 s POST, 2 s).
    slow_s, timeout_s = 1.0, 0.8
    judge = hardware_service.judge

    def slow_judge(*args: Any, **kwargs: Any) -> Any:
        time.sleep(slow_s)
        return judge(*args, **kwargs)

    monkeypatch.setattr(hardware_service, "judge", slow_judge)
    job_id = _job(api)
    claim = _claim(api, job_id)
    started = time.monotonic()
    assert _post(api, job_id, _log(_next(api, job_id, claim), claim, 0.01)).status_code == 200
    assert time.monotonic() - started >= slow_s
    assert interrupt_silent(database, timeout_s=timeout_s) == []
    assert api.get(f"{JOBS}/{job_id}").json()["status"] == "running"


def test_between_executions_the_service_learns_from_the_log(api: TestClient) -> None:
    job_id = _job(api, mode="between_executions")
    claim = _claim(api, job_id)
    spec = _next(api, job_id, claim)
    assert (spec["learn"], spec["learning_execution"]) == (False, True)  # it only plays
    missing = _post(api, job_id, _log(spec, claim, error_m=0.01))
    assert missing.status_code == 422
    assert missing.json()["errors"][0]["field"] == "q"
    L, M = spec["n_steps"], len(spec["w"])
    still = {"q": [spec["start_qpos"][:M]] * L, "q_dot": [[0.0] * M] * L}
    reply = _post(api, job_id, _log(spec, claim, error_m=0.01, **still))
    assert reply.status_code == 200, reply.text
    w = np.asarray(_next(api, job_id, claim)["w"])
    assert np.all(np.isfinite(w))
    assert np.abs(w).max() > 1e-3  # eq. 10 moved the weights off zero [N m]
    assert not np.allclose(w, np.asarray(spec["w"]) + 0.5)  # not the robot's w_end
