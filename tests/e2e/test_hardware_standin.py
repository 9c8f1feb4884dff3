"""Sim-to-real on the hardware stand-in (issue 24): `cmpdb robot-client` in its own process,
a coman_arm with +1.5 kg at the hand and 2x joint friction that the service does not know,
learning hardware jobs over HTTP.

Measured here (coman_arm, reach of tests.utils.cmp_create_body, e_c = 0.5 mm per step):
the TP learned in the service's simulation tracks at about 23 mm per step on the stand-in;
a hardware job from it meets e_c in about half the learning executions of one from zero.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cmpdb.robot_client import run_execution
from cmpdb.runtime import CmpRuntime
from db.models import Role
from server import access
from server.api.main import create_app
from server.client import CmpdbClient
from server.learning.robots import load_robot
from server.learning.sim.mismatch import MismatchedArm
from server.settings import Settings
from tests.utils import cheap_key_hasher, cmp_create_body, keyed_database, serving_in_thread

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
PAYLOAD_KG, FRICTION_SCALE = 1.5, 2.0
#: e_c per step of the hardware jobs [m]: tighter than the simulated job's 1 mm, so that
#: learning from zero takes long enough to tell a warm start from it.
MEAN_E_C_M = 0.5e-3
#: The service's silent-robot timeout in these tests [s].
TIMEOUT_S = 2.0


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """(root URL, writer key) of a service in a thread, with an embedded job runner."""
    url = f"sqlite:///{tmp_path_factory.mktemp('hardware') / 'cmpdb.sqlite3'}"
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(access, "_HASHER", cheap_key_hasher())
        keys = keyed_database(url, list(Role))
        settings = Settings(
            database_url=url,
            viewer_port=0,
            job_runner="embedded",
            job_workers=1,
            hardware_timeout_s=TIMEOUT_S,
        )
        with serving_in_thread(create_app(settings)) as base_url:
            yield base_url, keys[Role.WRITER]


@pytest.fixture(scope="module")
def client(service: tuple[str, str]) -> Iterator[CmpdbClient]:
    with CmpdbClient(service[0], api_key=service[1]) as opened:
        yield opened


@pytest.fixture(scope="module")
def sim_cmp(client: CmpdbClient) -> int:
    """A CMP whose TP a learn job learned in the service's simulation."""
    cmp_id = client.create_cmp(cmp_create_body(name="sim")).id
    job = client.wait(client.create_job({"type": "learn", "cmp_id": cmp_id}).id, timeout_s=120)
    assert job.status == "succeeded", job.failure_reason
    return cmp_id


def _robot_client(service: tuple[str, str], job_id: int) -> subprocess.Popen[bytes]:
    command = [sys.executable, "-m", "server.cli.main", "robot-client", "--url", service[0]]
    command += ["--api-key", service[1], "--job", str(job_id)]
    command += ["--payload-kg", str(PAYLOAD_KG), "--friction-scale", str(FRICTION_SCALE)]
    return subprocess.Popen(command, cwd=ROOT, env=dict(os.environ), stdout=subprocess.PIPE)


def _hardware_job(client: CmpdbClient, cmp_id: int, init: str) -> int:
    tau_s = client.export_cmp(cmp_id).dmp.tau_s
    n_steps = math.ceil(tau_s / 1e-3 - 1e-9)  # coman_arm's 1 ms control period
    body = {"type": "hardware", "cmp_id": cmp_id, "init": init, "max_iterations": 40}
    return client.create_job({**body, "e_c": MEAN_E_C_M * n_steps}).id


def _run(service: tuple[str, str], client: CmpdbClient, job_id: int) -> list[float]:
    process = _robot_client(service, job_id)
    out, _ = process.communicate(timeout=300)
    job = client.get_job(job_id)
    assert job.status == "succeeded", (job.failure_reason, out.decode()[-2000:])
    return job.e_p


def _learning_executions(client: CmpdbClient, job_id: int) -> int:
    """I of the job: its executions that ran eq. 10-11 (the checks with the TP fixed not)."""
    rows = client.list_iterations(job_id, limit=100, include_trajectory=True).data
    return sum(1 for row in rows if (row.trajectory or {}).get("learned", True))


def test_a_simulated_tp_misses_e_c_on_the_stand_in(client: CmpdbClient, sim_cmp: int) -> None:
    export = client.export_cmp(sim_cmp).model_dump(mode="json")
    robot = load_robot(export["robot"])
    errors = {}
    for payload_kg, scale in ((0.0, 1.0), (PAYLOAD_KG, FRICTION_SCALE)):
        arm = MismatchedArm(robot, robot.gains["low"], payload_kg=payload_kg, friction_scale=scale)
        runtime = CmpRuntime.from_export(export, tau_max_nm=arm.tau_max_nm, learn=False)
        log = run_execution(arm, runtime, np.asarray(export["start_qpos"]))
        errors[payload_kg] = log.e_p / log.times_s.size  # mean error per step [m]
    assert errors[0.0] < 1e-3  # on the model it was learned on, it meets 1 mm per step
    assert errors[PAYLOAD_KG] > 10e-3  # on the stand-in it misses e_c tenfold: 10 mm
    print(f"simulated TP: {errors[0.0] * 1e3:.2f} mm on the model, "
          f"{errors[PAYLOAD_KG] * 1e3:.2f} mm per step on the stand-in")  # fmt: skip


def test_a_warm_hardware_job_needs_half_the_executions_of_a_cold_one(
    service: tuple[str, str], client: CmpdbClient, sim_cmp: int
) -> None:
    warm_job = _hardware_job(client, sim_cmp, "current")
    warm = _run(service, client, warm_job)
    cold_cmp = client.create_cmp(cmp_create_body(name="cold")).id
    cold_job = _hardware_job(client, cold_cmp, "zero")
    cold = _run(service, client, cold_job)
    warm_i, cold_i = _learning_executions(client, warm_job), _learning_executions(client, cold_job)
    print(f"executions to e_c on the stand-in: {len(warm)} ({warm_i} learning) from the "
          f"simulated TP, {len(cold)} ({cold_i} learning) from zero")  # fmt: skip
    # Measured: 7 (5 learning) against 13 (11 learning). Half the learning executions, I of
    # eq. 14 as Exp. 2 counts it; the checks with the TP fixed come on top of both (the
    # convergence check, docs/decisions/convergence-check.md: 7 against 17 before it judged
    # from the last check's ratio, which saved the cold job four failed checks).
    assert 2 * warm_i <= cold_i
    assert len(warm) < len(cold)
    cmp = client.get_cmp(sim_cmp)
    assert cmp.provenance == "learned_on_hardware"
    assert cmp.metadata["learned_on_hardware"]["client"] == "the-writer/stand-in"


def test_a_killed_robot_client_resumes_and_completes(
    service: tuple[str, str], client: CmpdbClient
) -> None:
    cmp_id = client.create_cmp(cmp_create_body(name="killed")).id
    job_id = _hardware_job(client, cmp_id, "zero")
    process = _robot_client(service, job_id)
    deadline = time.monotonic() + 120
    while len(client.get_job(job_id).e_p) < 2:  # two executions stored, the third running
        assert time.monotonic() < deadline and process.poll() is None
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    stored = len(client.get_job(job_id).e_p)
    assert client.get_job(job_id).status == "running"
    job = client.wait(job_id, timeout_s=TIMEOUT_S + 10)
    assert job.status == "interrupted", job.failure_reason
    assert client.resume_job(job_id).status == "waiting"
    e_p = _run(service, client, job_id)
    assert len(e_p) > stored  # it went on from the stored executions
    rows = client.list_iterations(job_id, limit=200).data
    assert [row.iteration for row in rows] == list(range(len(e_p)))  # none twice, none lost
    print(f"killed robot client: {stored} executions stored before the kill, interrupted, "
          f"resumed, e_c met after {len(e_p)} in all")  # fmt: skip
