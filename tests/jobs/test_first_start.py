"""Team mode's first start on an empty PostgreSQL database (issue 28, item 3): APIs, workers
and procrastinate's schema step started together all succeed, and the schema is applied
once, at head."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import psycopg
import pytest
from alembic.script import ScriptDirectory

from bench.service import wait_until_up
from db.migrate import alembic_config
from server.jobs.distributed import conninfo, ensure_schema
from tests.jobs import processes

STARTERS = 4
START_TIMEOUT_S = 120.0


def _schema(url: str) -> tuple[list[str], int]:
    """(the rows of alembic_version, how many procrastinate_jobs tables exist)."""
    with psycopg.connect(conninfo(url)) as connection:
        versions = [row[0] for row in connection.execute("SELECT version_num FROM alembic_version")]
        tables = connection.execute(
            "SELECT count(*) FROM pg_tables WHERE tablename = 'procrastinate_jobs'"
        ).fetchone()
    return versions, int(tables[0]) if tables else 0


def _head() -> str:
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None
    return head


def test_schema_steps_started_at_once_all_succeed(fresh_db_url: Callable[[str], str]) -> None:
    url = fresh_db_url("postgresql")
    start = threading.Barrier(STARTERS)

    def step() -> None:
        start.wait()  # as close to simultaneous as threads get: each opens its own connection
        ensure_schema(url)

    with ThreadPoolExecutor(STARTERS) as pool:
        for future in [pool.submit(step) for _ in range(STARTERS)]:
            future.result()  # raises what the step raised
    with psycopg.connect(conninfo(url)) as connection:
        functions = connection.execute(
            "SELECT count(*) FROM pg_proc WHERE proname = 'procrastinate_fetch_job_v2'"
        ).fetchone()
    assert functions is not None and functions[0] == 1


@pytest.mark.slow
def test_two_apis_and_two_workers_start_together(
    fresh_db_url: Callable[[str], str], tmp_path: Path
) -> None:
    url = fresh_db_url("postgresql")
    env = {"CMPDB_JOB_RUNNER": "procrastinate"}
    logs = [tmp_path / f"start{i}.log" for i in range(4)]
    # --burst: a worker exits 0 once it has started and found the queue empty.
    workers = [processes.worker(url, log, "--burst") for log in logs[:2]]
    apis = [processes.spawn_serve(url, log, **env) for log in logs[2:]]
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        for worker, log in zip(workers, logs, strict=False):
            code = worker.wait(timeout=max(deadline - time.monotonic(), 1.0))
            assert code == 0, log.read_text()
        for (api, base), log in zip(apis, logs[2:], strict=True):
            try:
                wait_until_up(base, api, timeout_s=max(deadline - time.monotonic(), 1.0))
            except Exception as exc:
                raise AssertionError(log.read_text()) from exc
    finally:
        for process in [*workers, *(api for api, _base in apis)]:
            if process.poll() is None:
                process.kill()
                process.wait()
    assert _schema(url) == ([_head()], 1)  # one version row, at head; one queue
