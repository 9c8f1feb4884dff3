"""Distributed runner (team mode): `cmpdb worker` processes take jobs through procrastinate.

procrastinate is a task queue inside PostgreSQL (no other broker): the API defers a task
naming the job id, any worker on any machine runs the same job function as the embedded
runner, and cancelling asks procrastinate to abort as well as setting the job's flag.
"""

from __future__ import annotations

import logging

import procrastinate
from psycopg.errors import DuplicateObject, DuplicateTable

from server.jobs.execute import run_job

log = logging.getLogger(__name__)
QUEUE = "cmpdb"
TASK = "cmpdb.run_job"


def conninfo(database_url: str) -> str:
    """psycopg's URL from SQLAlchemy's (``postgresql+psycopg://`` -> ``postgresql://``)."""
    if not database_url.startswith(("postgresql", "postgres")):
        raise ValueError("the distributed runner needs a PostgreSQL CMPDB_DATABASE_URL")
    _scheme, rest = database_url.split("://", 1)
    return f"postgresql://{rest}"


def make_app(database_url: str, *, sync: bool = False) -> procrastinate.App:
    """The worker's app (async connector) or, with ``sync``, the API's (defers from threads)."""
    info = conninfo(database_url)
    connector = (
        procrastinate.SyncPsycopgConnector(conninfo=info)
        if sync
        else procrastinate.PsycopgConnector(conninfo=info)
    )
    app = procrastinate.App(connector=connector)

    @app.task(name=TASK, queue=QUEUE, pass_context=True)
    def run(context: procrastinate.JobContext, job_id: int) -> str:
        worker = f"procrastinate:{context.job.id}"
        return run_job(database_url, job_id, worker=worker, should_abort=context.should_abort)

    return app


def ensure_schema(database_url: str) -> None:
    """Apply procrastinate's tables once per database (idempotent)."""
    app = make_app(database_url, sync=True)
    with app.open():
        connector = app.connector
        exists = connector.execute_query_one(
            "SELECT to_regclass('procrastinate_jobs') IS NOT NULL AS present"
        )
        if exists and exists["present"]:
            return
        try:
            app.schema_manager.apply_schema()
        except (DuplicateObject, DuplicateTable):  # another process applied it first
            log.info("procrastinate schema applied concurrently")


class ProcrastinateRunner:
    """What the API uses in team mode: defers jobs instead of running them."""

    def __init__(self, database_url: str) -> None:
        self.database_url = database_url
        self.app = make_app(database_url, sync=True)

    def start(self, _database: object) -> list[int]:
        ensure_schema(self.database_url)
        self.app.open()
        return []

    def submit(self, job_id: int) -> int:
        return int(self.app.configure_task(TASK).defer(job_id=job_id))

    def abort(self, procrastinate_id: int) -> None:
        self.app.job_manager.cancel_job_by_id(procrastinate_id, abort=True)

    def close(self) -> None:
        self.app.close()


def run_worker(database_url: str, *, concurrency: int = 1, wait: bool = True) -> None:
    """Process jobs until stopped (``wait=False``: until the queue is empty)."""
    ensure_schema(database_url)
    app = make_app(database_url)
    with app.open():
        app.run_worker(queues=[QUEUE], concurrency=concurrency, wait=wait)


__all__ = ["QUEUE", "TASK", "ProcrastinateRunner", "make_app", "run_worker"]
