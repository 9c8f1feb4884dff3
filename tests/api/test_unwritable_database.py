"""A SQLite database made immutable while the service runs gets 503s, and the service lives
on (issue 28: ``chattr +i`` on its files, and the next write killed `cmpdb serve` with no
log line: a SIGBUS from SQLite's memory map of the -shm file).

`cmpdb serve` runs as a real process, as a SIGBUS would end the test's own. ``chattr``
needs root (CAP_LINUX_IMMUTABLE) and a file system with attributes (ext4 here, for the temp
dir); where either is missing the test is skipped, naming why.
"""

from __future__ import annotations

import shutil
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from server.api.routes.health import HEALTH_DB_CHECK_S
from tests.jobs.processes import descendants, kill_tree, serve
from tests.utils import cmp_create_body

pytestmark = pytest.mark.slow


def _chattr(flag: str, *paths: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["chattr", flag, *map(str, paths)], capture_output=True, text=True, check=False
    )


@pytest.fixture
def attributes_dir(tmp_path: Path) -> Iterator[Path]:
    """``tmp_path`` where chattr works; every file is made mutable again at the end (else
    the temp dir could not be removed)."""
    probe = tmp_path / "probe"
    probe.touch()
    if shutil.which("chattr") is None:
        pytest.skip("no chattr here")
    result = _chattr("+i", probe)
    if result.returncode != 0:
        pytest.skip(f"chattr +i fails in {tmp_path}: {result.stderr.strip()}")
    _chattr("-i", probe)
    try:
        yield tmp_path
    finally:
        _chattr("-i", *tmp_path.iterdir())


#: Which files are made immutable, and what a read then answers: the -shm file alone is the
#: SIGBUS case (a reader writes its read mark there too); the main file alone leaves reads.
CASES = {
    "wal-index": (("-shm",), 503),
    "all-files": (("", "-wal", "-shm"), 503),
    "main-file": (("",), 200),
}


def _health_after(base: str, timeout_s: float, wanted: int) -> int:
    """GET /health's status once it is ``wanted``, or the last one after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while (status := httpx.get(f"{base}/health").status_code) != wanted:
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)
    return status


@pytest.mark.parametrize("case", list(CASES))
def test_an_immutable_database_is_a_503_not_a_dead_service(attributes_dir, case) -> None:
    suffixes, read_status = CASES[case]
    database = attributes_dir / "immutable.sqlite3"
    log_path = attributes_dir / "serve.log"
    server, base = serve(f"sqlite:///{database}", log_path)
    tree = descendants(server.pid)
    try:
        assert httpx.post(f"{base}/cmps", json=cmp_create_body(name="before")).status_code == 201
        files = [Path(f"{database}{suffix}") for suffix in suffixes]
        assert all(path.exists() for path in files), files  # WAL mode: all three exist
        assert _chattr("+i", *files).returncode == 0
        writes = [httpx.post(f"{base}/cmps", json=cmp_create_body(name=f"w{i}")) for i in range(3)]
        read = httpx.get(f"{base}/cmps")
        # /health answers from a check at most HEALTH_DB_CHECK_S old: the next one tells
        health = _health_after(base, HEALTH_DB_CHECK_S + 5.0, 503 if read_status == 503 else 200)
        still_running = server.poll() is None
        assert _chattr("-i", *files).returncode == 0
        again = httpx.post(f"{base}/cmps", json=cmp_create_body(name="after"))
        names = [cmp["name"] for cmp in httpx.get(f"{base}/cmps").json()["data"]]
    finally:
        _chattr("-i", *attributes_dir.iterdir())
        tree = {**tree, **descendants(server.pid)}
        server.terminate()
        server.wait(timeout=20)
        kill_tree(server.pid, tree)
    log = log_path.read_text(errors="replace")
    assert still_running, log[-3000:]
    for response in writes:
        assert response.status_code == 503, response.text
        assert response.headers["content-type"] == "application/problem+json"
        assert response.json()["type"] == "/problems/unavailable"
        assert "cannot be written" in response.json()["detail"]
        assert response.headers["retry-after"] == "5"
    assert read.status_code == read_status, read.text
    assert health == (503 if read_status == 503 else 200)
    assert f"{database}{suffixes[0]} is not writable" in log  # the log names the file
    assert again.status_code == 201, again.text  # writable again: it writes again
    assert sorted(names) == ["after", "before"]  # nothing lost, nothing half-written
