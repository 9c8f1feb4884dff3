"""`cmpdb serve` as a real process, and its process tree read from /proc (psutil is not a
dependency): for the tests that kill processes."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from bench.service import free_port, wait_until_up
from db.engine import Database
from db.repository.jobs import get_job

REPO_ROOT = Path(__file__).resolve().parents[2]


def serve(url: str, log_path: Path, **env: str) -> tuple[subprocess.Popen[bytes], str]:
    """`cmpdb serve` on ``url`` in a session of its own (so that killing it kills only it);
    returns the process and its API base URL once it answers."""
    server, base = spawn_serve(url, log_path, **env)
    try:
        wait_until_up(base, server, timeout_s=60.0)
    except Exception:
        kill_tree(server.pid, descendants(server.pid))
        raise
    return server, base


def spawn_serve(url: str, log_path: Path, **env: str) -> tuple[subprocess.Popen[bytes], str]:
    """`cmpdb serve` as :func:`serve` starts it, returned at once: (process, API base URL)."""
    port = free_port()
    command = [sys.executable, "-m", "server.cli.main", "serve", "--port", str(port)]
    command += ["--database-url", url, "--viewer-port", "0"]
    with log_path.open("ab") as log:
        server = subprocess.Popen(
            command,
            cwd=REPO_ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env={**os.environ, **env},
        )
    return server, f"http://127.0.0.1:{port}/api/v1"


def worker(url: str, log_path: Path, *args: str, **env: str) -> subprocess.Popen[bytes]:
    """`cmpdb worker` on ``url`` (``args``: more of its options), logging to ``log_path``."""
    command = [sys.executable, "-m", "server.cli.main", "worker", "--database-url", url, *args]
    with log_path.open("ab") as log:
        return subprocess.Popen(
            command,
            cwd=REPO_ROOT,
            stdout=log,
            stderr=subprocess.STDOUT,
            env={**os.environ, **env},
        )


def thread_niceness(pid: int) -> dict[int, int]:
    """The niceness of each thread of ``pid`` (Linux keeps one per thread), by thread id."""
    found: dict[int, int] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with contextlib.suppress(OSError), open(f"/proc/{pid}/task/{tid}/stat") as stat:
            found[int(tid)] = int(stat.read().rsplit(")", 1)[1].split()[16])  # field 19
    return found


def _stat(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after the command name (state first), None if gone."""
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().rsplit(")", 1)[1].split()
    except OSError:
        return None


def start_time(pid: int) -> int | None:
    """When ``pid`` started (clock ticks since boot), or None when it is gone or a zombie:
    with the pid, it names one process even if the pid is reused later."""
    fields = _stat(pid)
    if fields is None or fields[0] in ("Z", "X"):
        return None
    return int(fields[19])


def descendants(pid: int) -> dict[int, int]:
    """Every live process below ``pid`` (children, theirs, ...) -> its start time."""
    parents: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (fields := _stat(int(entry))) is not None:
            parents.setdefault(int(fields[1]), []).append(int(entry))
    found: dict[int, int] = {}
    todo = list(parents.get(pid, []))
    while todo:
        child = todo.pop()
        started = start_time(child)
        if started is not None:
            found[child] = started
        todo.extend(parents.get(child, []))
    return found


def alive(processes: dict[int, int]) -> list[int]:
    """Which of ``processes`` (pid -> start time) still run."""
    return [pid for pid, started in processes.items() if start_time(pid) == started]


def kill_tree(pid: int, processes: dict[int, int]) -> None:
    """SIGKILL ``pid`` and what still runs of ``processes`` (a test's cleanup)."""
    for target in [pid, *alive(processes)]:
        with contextlib.suppress(ProcessLookupError):
            os.kill(target, signal.SIGKILL)


def poll(check: Callable[[], object], timeout_s: float, what: str) -> object:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if value := check():
            return value
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def job_row(url: str, job_id: int) -> tuple[str, str | None, list[str], str | None]:
    """(status, worker, status history, failure reason) of a job, read from the database."""
    database = Database.connect(url)
    try:
        with database.read() as session:
            job = get_job(session, job_id=job_id)
            return job.status, job.worker, list(job.status_history), job.failure_reason
    finally:
        database.close()


def process_state(pid: int) -> str | None:
    """``pid``'s state letter (R running, S sleeping, T stopped, Z zombie), None if gone."""
    fields = _stat(pid)
    return None if fields is None else fields[0]
