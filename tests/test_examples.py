"""examples/ run as a user runs them: a subprocess each, the HTTP ones against `cmpdb serve`."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from bench.service import serving

pytestmark = pytest.mark.slow  # each example learns end to end: not in make test-fast

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
README = EXAMPLES.parent / "README.md"
#: Where the README's quick start finds `make run`'s service.
README_BASE_URL = "http://127.0.0.1:8000"
#: Each example's own limit [s]; this file takes about 15 s on this 2-core host.
TIMEOUT_S = 120


def run_example(name: str, *args: str) -> str:
    """The example's stdout; fails the test on a nonzero exit status, with its output."""
    # The service is named on the command line: an inherited CMPDB_URL must not win.
    env = {k: v for k, v in os.environ.items() if k not in ("CMPDB_URL", "CMPDB_API_KEY")}
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True,
        text=True,
        timeout=TIMEOUT_S,
        env=env,
    )
    assert done.returncode == 0, f"{name} exited {done.returncode}:\n{done.stdout}{done.stderr}"
    return done.stdout


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, str]]:
    """(API base URL, a writer key) of `cmpdb serve` on a temporary SQLite database."""
    url = f"sqlite:///{tmp_path_factory.mktemp('examples') / 'cmpdb.sqlite3'}"
    with serving(url) as base:
        # A key once the service has made the schema: from now on every request needs one.
        command = ["keys", "create", "--role", "writer", "--name", "examples"]
        created = subprocess.run(
            [sys.executable, "-m", "server.cli.main", *command, "--database-url", url],
            capture_output=True,
            text=True,
            check=True,
            timeout=TIMEOUT_S,
        )
        yield base, created.stdout.split()[-1]


def test_learn_reach_converges_with_the_core_alone() -> None:
    out = run_example("learn_reach.py")
    assert "execution 1 (learning)" in out
    assert "converged" in out
    (final_mm,) = re.findall(r"^final mean error ([\d.]+) mm$", out, re.M)
    assert float(final_mm) < 1.0  # e_c is a mean of 1 mm per step


def test_store_and_generalize(service: tuple[str, str]) -> None:
    base, key = service
    out = run_example("store_and_generalize.py", "--url", base, "--api-key", key)
    assert len(re.findall(r"^CMP \d+ learned: mean error", out, re.M)) == 2, out
    (n_examples,) = re.findall(r"^generalized at \(0.129, 0.054\) from (\d+) CMPs", out, re.M)
    assert int(n_examples) >= 2  # these two, and watch_job's if it ran first


def test_watch_job_prints_the_stream_to_its_end(service: tuple[str, str]) -> None:
    base, key = service
    out = run_example("watch_job.py", "--url", base, "--api-key", key)
    lines = out.splitlines()
    assert "status running" in lines and "execution 1: e_p" in out
    assert re.fullmatch(r"job \d+ succeeded", lines[-1]), lines[-1]
    assert lines[-2] == "status succeeded"  # the stream's last event, then the summary


def test_the_readme_quick_start_runs_as_shown(tmp_path: Path) -> None:
    """The README's Python block, against a fresh service on loopback with no key (as
    `make run` starts it), only its URL changed: it stores, learns and prints the result."""
    (block,) = re.findall(
        r"^## Quick start\n.*?```python\n(.*?)```", README.read_text(), re.M | re.S
    )
    assert README_BASE_URL in block
    with serving(f"sqlite:///{tmp_path / 'cmpdb.sqlite3'}") as base:
        script = tmp_path / "quick_start.py"
        script.write_text(block.replace(README_BASE_URL, base.removesuffix("/api/v1")))
        done = subprocess.run(
            [sys.executable, str(script)], capture_output=True, text=True, timeout=TIMEOUT_S
        )
    assert done.returncode == 0, done.stdout + done.stderr
    (mean_mm,) = re.findall(r"^succeeded learned ([\d.]+) mm mean error$", done.stdout, re.M)
    assert float(mean_mm) < 1.0  # e_c is a mean of 1 mm per step
