"""``cmpdb jobs create-hardware``: the job it creates waits for a robot client with the
options given; a bad value is refused before anything is sent, a refused job with the
service's reason (the README's workflow runs it to the end: test_readme_workflow.py)."""

from __future__ import annotations

import json

from server.client import CmpdbClient
from tests.cli.conftest import Remote, failed_cleanly, invoke
from tests.utils import cmp_create_body


def _cmp(remote: Remote) -> int:
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        return client.create_cmp(cmp_create_body(name="for the robot")).id


def test_it_creates_a_waiting_hardware_job_with_the_options_given(remote: Remote) -> None:
    cmp_id = _cmp(remote)
    argv = ["jobs", "create-hardware", str(cmp_id), "--mode", "between_executions"]
    result = remote.run(*argv, "--e-c", "0.5", "--max-iterations", "7", "--json")
    assert result.exit_code == 0, result.output
    job_id = json.loads(result.stdout)["id"]
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        job = client.get_job(job_id)
    assert (job.type, job.status) == ("hardware", "waiting")
    params = job.params
    assert (params["cmp_id"], params["init"], params["mode"]) == (
        cmp_id,
        "zero",
        "between_executions",
    )
    assert (params["e_c"], params["max_iterations"]) == (0.5, 7)
    assert remote.run("jobs", "cancel", str(job_id)).exit_code == 0  # no robot will claim it


def test_a_misspelt_init_is_refused_before_anything_is_sent() -> None:
    # no --url: a value sent would meet no service and fail otherwise
    result = invoke("jobs", "create-hardware", "1", "--init", "generalized")
    assert result.exit_code == 2
    assert "generalized" in result.output and "zero" in result.output


def test_init_current_without_a_tp_says_why(remote: Remote) -> None:
    result = remote.run("jobs", "create-hardware", str(_cmp(remote)), "--init", "current")
    assert failed_cleanly(result), result.output
    assert "has no TP to start from: use init 'zero'" in result.output
