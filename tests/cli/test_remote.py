"""Each remote command once against the real service: robots, cmps, learn --cmp --watch,
generalize, expand, jobs; errors end with their message and exit status 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from db.engine import Database
from db.models import JobRecord
from server.client import CmpdbClient
from tests.cli.conftest import Remote, failed_cleanly, invoke
from tests.utils import cmp_create_body, free_port


def _create_cmp(remote: Remote, name: str, query: tuple[float, float] = (0.1, 0.0)) -> int:
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        return client.create_cmp(cmp_create_body(name=name, query=query)).id


@pytest.fixture(scope="module")
def learned(remote: Remote) -> tuple[int, str]:
    """A CMP learned by `cmpdb learn --cmp ID --watch`, and that command's output."""
    cmp_id = _create_cmp(remote, "learned")
    result = remote.run("learn", "--cmp", str(cmp_id), "--watch")
    assert result.exit_code == 0, result.output
    return cmp_id, result.output


def test_learn_watch_follows_the_job_to_its_end(learned: tuple[int, str]) -> None:
    _, output = learned
    assert "succeeded" in output
    assert "e_p" in output and "executions" in output


def test_robots_table_and_json(remote: Remote) -> None:
    table = remote.run("robots")
    assert table.exit_code == 0, table.output
    assert "coman_arm" in table.output
    names = [r["name"] for r in json.loads(remote.run("robots", "--json").stdout)["data"]]
    assert "coman_arm" in names


def test_cmps_list_show_export_import_delete(remote: Remote, tmp_path: Path) -> None:
    cmp_id = _create_cmp(remote, "to export")
    listed = json.loads(remote.run("cmps", "list", "--json").stdout)
    assert cmp_id in [c["id"] for c in listed["data"]]
    assert "of" in remote.run("cmps", "list").output
    shown = remote.run("cmps", "show", str(cmp_id))
    assert shown.exit_code == 0 and "to export" in shown.output
    out = tmp_path / "cmp.json"
    assert remote.run("cmps", "export", str(cmp_id), "--out", str(out)).exit_code == 0
    assert json.loads(out.read_text())["name"] == "to export"
    imported = json.loads(remote.run("cmps", "import", str(out), "--json").stdout)
    assert imported["provenance"] == "imported" and imported["id"] != cmp_id
    deleted = remote.run("cmps", "delete", str(imported["id"]), "--version", "1")
    assert deleted.exit_code == 0, deleted.output
    gone = remote.run("cmps", "show", str(imported["id"]))
    assert failed_cleanly(gone), gone.output
    assert "error:" in gone.output and "not found" in gone.output.lower()


def test_stale_version_and_invalid_say_why(remote: Remote, tmp_path: Path) -> None:
    cmp_id = _create_cmp(remote, "versioned")
    stale = remote.run("cmps", "delete", str(cmp_id), "--version", "7")
    assert failed_cleanly(stale) and "409" in stale.output, stale.output
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema_version": 1, "robot": "coman_arm"}))
    invalid = remote.run("cmps", "import", str(bad))
    assert failed_cleanly(invalid) and "name" in invalid.output, invalid.output  # the field
    missing = remote.run("cmps", "import", str(tmp_path / "none.json"))
    assert failed_cleanly(missing), missing.output


def test_generalize_from_the_learned_cmp(remote: Remote, learned: tuple[int, str]) -> None:
    result = remote.run("generalize", "--robot", "coman_arm", "--query", "0.1,0.0", "--persist")
    assert result.exit_code == 0, result.output
    assert "1 learned CMPs" in result.output and "stored as CMP" in result.output
    bad = remote.run("generalize", "--robot", "coman_arm", "--query", "0.1,x")
    assert failed_cleanly(bad) and "comma-separated" in bad.output


def test_expand_prints_its_job_and_watches_it(
    remote: Remote, learned: tuple[int, str], tmp_path: Path
) -> None:
    queries = tmp_path / "queries.json"
    queries.write_text("[[0.1, 0]]")
    queued = remote.run("expand", "--robot", "coman_arm", "--queries-file", str(queries), "--json")
    job_id = json.loads(queued.stdout)["id"]
    watched = remote.run("jobs", "watch", str(job_id))
    assert watched.exit_code == 0, watched.output
    assert f"job {job_id} (expand) succeeded" in watched.output
    as_json = remote.run("jobs", "watch", str(job_id), "--json")  # the history, replayed
    assert json.loads(as_json.stdout)["status"] == "succeeded"
    assert "e_p" in as_json.stderr
    shown = remote.run("jobs", "show", str(job_id))
    assert "stored_generalized" in shown.output or "learned" in shown.output
    assert str(job_id) in remote.run("jobs", "list").output
    queries.write_text("[[0.1, 0], [0, 0.1]]")
    batched = remote.run(
        "expand", "--robot", "coman_arm", "--queries-file", str(queries), "--batch-size", "2",
        "--free-space-only", "--gain-floor", "--json",
    )  # fmt: skip
    batched_id = json.loads(batched.stdout)["id"]
    finished = json.loads(remote.run("jobs", "watch", str(batched_id), "--json").stdout)
    assert finished["params"]["batch_size"] == 2
    assert finished["params"]["learn_in_contact"] is False  # the opt-in, as the job's setting
    assert finished["params"]["gain_floor"] is True  # the other opt-in, the same way
    assert [r["outcome"] != "failed" for r in finished["query_results"]] == [True, True]
    none = remote.run("expand", "--robot", "coman_arm")
    assert failed_cleanly(none) and "--query" in none.output
    queries.write_text('{"queries": []}')
    wrong = remote.run("expand", "--robot", "coman_arm", "--queries-file", str(queries))
    assert failed_cleanly(wrong) and "JSON list" in wrong.output


def test_cancel_then_resume_a_job(remote: Remote, learned: tuple[int, str]) -> None:
    first, second = _create_cmp(remote, "busy"), _create_cmp(remote, "queued", (0.0, 0.1))
    # An e_c no execution meets: the one worker is busy for a while, the next job waits. On
    # the numpy reference loop, for 100 executions: the compiled loop ends 15 in ~0.1 s, before
    # the cancel below arrives (measured: 2 of 3 runs failed so).
    busy_args = ("--cmp", str(first), "--e-c", "1e-9", "--engine", "reference")
    busy = json.loads(remote.run("learn", *busy_args, "--max-iterations", "100", "--json").stdout)
    queued = json.loads(remote.run("learn", "--cmp", str(second), "--json").stdout)
    cancelled = remote.run("jobs", "cancel", str(queued["id"]))
    assert cancelled.exit_code == 0 and "cancelled" in cancelled.output, cancelled.output
    refused = remote.run("jobs", "resume", str(queued["id"]))  # only an interrupted job
    assert failed_cleanly(refused) and "409" in refused.output
    assert remote.run("jobs", "cancel", str(busy["id"])).exit_code == 0  # within one execution
    database = Database.connect(remote.database_url)
    try:  # as a service restart leaves a job it was running
        with database.transaction() as session:
            session.get_one(JobRecord, queued["id"]).status = "interrupted"
    finally:
        database.close()
    resumed = remote.run("jobs", "resume", str(queued["id"]), "--watch")
    assert resumed.exit_code == 0, resumed.output
    assert "succeeded" in resumed.output


def test_learn_options_of_the_other_mode_are_refused(remote: Remote) -> None:
    result = remote.run("learn", "--init", "zero")
    assert failed_cleanly(result) and "--init need --cmp" in result.output
    result = remote.run("learn", "--gain-floor")  # the opt-in is a job's option
    assert failed_cleanly(result) and "--gain-floor need --cmp" in result.output
    result = remote.run("learn", "--cmp", "1", "--offset", "0.1", "0", "0")
    assert failed_cleanly(result) and "--offset" in result.output


def test_api_key_flag_and_401_without(remote: Remote) -> None:
    without = remote.run("robots", key=None)
    assert failed_cleanly(without) and "401" in without.output, without.output
    flagged = invoke("robots", "--url", remote.base_url, "--api-key", remote.key)
    assert flagged.exit_code == 0, flagged.output


def test_unreachable_url_is_named() -> None:
    url = f"http://127.0.0.1:{free_port()}"
    result = invoke("jobs", "list", "--url", url)
    assert failed_cleanly(result), result.output
    assert f"could not reach {url}" in result.output
    bad = invoke("robots", "--url", "ftp://example.org")
    assert failed_cleanly(bad) and "http://" in bad.output
