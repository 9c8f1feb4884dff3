"""The README's "From simulation to the robot" runs as shown (issue 24's "done when").

Each ``cmpdb`` line of the section's ``bash`` block runs, in order, through the CLI against a
real service in a thread on an empty SQLite database with no key (on loopback, as ``make
run``'s), from the checkout's root (the block names ``examples/demos/reach.csv``). Nothing is
substituted but the service's URL in the block's ``export``: the block's ids are those an
empty database gives (CMP 1, learn job 1, hardware job 2), and the test checks that each
command printed the id the next one names.
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

from server.api.main import create_app
from server.client import CmpdbClient
from server.settings import Settings
from tests.cli.conftest import invoke
from tests.utils import serving_in_thread

ROOT = Path(__file__).resolve().parents[2]
SECTION = "From simulation to the robot"
README_URL = "http://127.0.0.1:8000"


def workflow() -> tuple[str, list[list[str]]]:
    """The block's exported URL and its ``cmpdb`` commands (argv without ``cmpdb``)."""
    text = (ROOT / "README.md").read_text()
    found = re.search(rf"^## {SECTION}\n.*?```bash\n(.*?)```", text, re.M | re.S)
    assert found, f"README.md has no bash block under '## {SECTION}'"
    url, commands = None, []
    for line in found.group(1).replace("\\\n", " ").splitlines():
        argv = shlex.split(line, comments=True)
        if not argv:
            continue
        if argv[0] == "export":
            url = dict(arg.split("=", 1) for arg in argv[1:])["CMPDB_URL"]
            continue
        assert argv[0] == "cmpdb", f"not a cmpdb command: {line}"
        commands.append(argv[1:])
    assert url is not None, "the block exports no CMPDB_URL"
    return url, commands


@pytest.fixture
def service(tmp_path: Path) -> Iterator[str]:
    url = f"sqlite:///{tmp_path / 'cmpdb.sqlite3'}"
    settings = Settings(database_url=url, viewer_port=0, job_runner="embedded", job_workers=1)
    with serving_in_thread(create_app(settings)) as base_url:
        yield base_url


def test_the_workflow_names_every_step() -> None:
    url, commands = workflow()
    assert url == README_URL  # make run's service
    shown = [" ".join(argv[:2]) for argv in commands]
    for step in ("cmps create", "learn --cmp", "jobs create-hardware", "robot-client --job"):
        assert any(line.startswith(step) for line in shown), (step, shown)
    assert any(line.startswith("generalize") for line in shown), shown


@pytest.mark.slow  # a learn job and a hardware job: about 5 s here
def test_the_readme_workflow_runs_as_shown(service: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    _, commands = workflow()
    outputs = []
    for argv in commands:
        result = invoke(*argv, env={"CMPDB_URL": service})
        assert result.exit_code == 0, (argv, result.output)
        outputs.append(result.output)
    printed = "\n".join(outputs)
    # the ids the block names are the ones the commands before printed
    assert "created CMP 1 " in printed and "job 1 queued" in printed, printed
    assert "job 2 waiting" in printed, printed
    with CmpdbClient(service) as client:
        learn, hardware = client.get_job(1), client.get_job(2)
        cmp = client.get_cmp(1)
    assert learn.type == "learn" and learn.status == "succeeded"
    assert hardware.type == "hardware" and hardware.status == "succeeded"
    assert hardware.params["init"] == "current"  # it started from the simulated TP
    assert cmp.provenance == "learned_on_hardware" and cmp.source_job_id == 2
    assert f"job 2: succeeded after {len(hardware.e_p)} executions" in printed
