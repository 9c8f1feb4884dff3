"""Shared by the HTTP benchmarks: `cmpdb serve` in a subprocess on a free loopback port."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

import httpx


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def wait_until_up(base: str, server: subprocess.Popen[bytes], timeout_s: float = 30.0) -> None:
    """Poll ``{base}/health`` until it answers 200; fail if the server process exits."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise RuntimeError(f"cmpdb serve exited with {server.returncode}")
        try:
            if httpx.get(f"{base}/health", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise RuntimeError("cmpdb serve did not come up")


@contextmanager
def serving(
    database_url: str, *, viewer_port: int = 0, env: Mapping[str, str] | None = None
) -> Iterator[str]:
    """`cmpdb serve` in a subprocess on a free loopback port; yields its API base URL."""
    with serving_process(database_url, viewer_port=viewer_port, env=env) as (base, _):
        yield base


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system) of process ``pid`` itself, not its children [s] (Linux)."""
    with open(f"/proc/{pid}/stat") as stat:
        fields = stat.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@contextmanager
def serving_process(
    database_url: str, *, viewer_port: int = 0, env: Mapping[str, str] | None = None
) -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """As :func:`serving`, and the server's process too."""
    port = free_port()
    command = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(port)]
    server = subprocess.Popen(
        [*command, "--database-url", database_url, "--viewer-port", str(viewer_port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "CMPDB_VIEWER_PORT": str(viewer_port), **(env or {})},
    )
    try:
        base = f"http://127.0.0.1:{port}/api/v1"
        wait_until_up(base, server)
        yield base, server
    finally:
        server.terminate()
        server.wait(timeout=20)
