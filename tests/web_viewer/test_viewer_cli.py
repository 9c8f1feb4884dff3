"""``cmpdb viewer``: the live view alone (compose's viewer service), stopped by SIGTERM."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import httpx
import pytest

from db.engine import Database
from db.migrate import upgrade
from tests.utils import free_port


@pytest.mark.slow  # a viewer process: not in make test-fast
def test_viewer_command_serves_until_sigterm(tmp_path) -> None:
    url = f"sqlite:///{tmp_path / 'viewer.sqlite3'}"
    database = Database.connect(url)
    upgrade(database.engine)  # in compose the API migrates; the viewer only reads
    database.close()
    port = free_port()
    command = [sys.executable, "-m", "server.cli.main", "viewer", "--host", "127.0.0.1"]
    command += ["--port", str(port), "--database-url", url]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 30.0
        while True:
            assert process.poll() is None, process.communicate()[0].decode()
            try:
                page = httpx.get(f"http://127.0.0.1:{port}/", timeout=2.0)
                break
            except httpx.TransportError:
                assert time.monotonic() < deadline, "no live view after 30 s"
                time.sleep(0.1)
        assert page.status_code == 200 and "<title>Viser</title>" in page.text
        process.send_signal(signal.SIGTERM)  # what `docker stop` sends
        output = process.communicate(timeout=10.0)[0].decode()
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 0, output
    assert f"live view http://localhost:{port}" in output
