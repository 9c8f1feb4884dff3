"""Distributed runner (team mode): `cmpdb worker` processes take jobs through procrastinate.

procrastinate is a task queue inside PostgreSQL (no other broker): the API defers a task
naming the job id, any worker on any machine runs the same job function as the embedded
runner, and cancelling asks procrastinate to abort as well as setting the job's flag.
"""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import Callable

from db.migrate import SCHEMA_LOCK_KEY
from server.extras import needs
from server.jobs.execute import run_job
from server.jobs.heartbeat import EXIT_HEARTBEAT_LOST
from server.jobs.team_worker import TeamWorker

with needs("team", "the procrastinate job runner (team mode)"):
    import procrastinate
    import procrastinate.exceptions
    import procrastinate.jobs
    import procrastinate.schema
    import psycopg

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
    # A worker's connections say whose they are in pg_stat_activity (operators, tests).
    named = {"application_name": f"cmpdb worker {os.getpid()}"}
    connector = (
        procrastinate.SyncPsycopgConnector(conninfo=info)
        if sync
        else procrastinate.PsycopgConnector(conninfo=info, kwargs=named)
    )
    app = procrastinate.App(connector=connector)

    @app.task(name=TASK, queue=QUEUE, pass_context=True)
    def run(context: procrastinate.JobContext, job_id: int) -> str:
        worker = f"procrastinate:{context.job.id}"
        return run_job(database_url, job_id, worker=worker, should_abort=context.should_abort)

    return app


def ensure_schema(database_url: str) -> None:
    """Apply procrastinate's tables once per database.

    APIs and workers that start together on an empty database take turns under the schema's
    advisory lock (the one Alembic upgrades hold): the first applies it, the others find it.
    Unlocked, two of them created the same types at once ("UniqueViolation", wrapped by
    procrastinate as "ConnectorException: Database error.").
    """
    with psycopg.connect(conninfo(database_url), autocommit=True) as connection:
        # Session-level: released when the connection closes, even if applying fails.
        connection.execute("SELECT pg_advisory_lock(%s)", (SCHEMA_LOCK_KEY,))
        found = connection.execute("SELECT to_regclass('procrastinate_jobs') IS NOT NULL")
        if (row := found.fetchone()) and row[0]:
            return
        with connection.transaction():  # all of it or nothing, for the next one to retry
            connection.execute(procrastinate.schema.SchemaManager.get_schema())
        log.info("procrastinate schema applied")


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

    def abort(self, queue_id: int) -> None:
        """procrastinate's abort of its job ``queue_id``: a still-queued task is dropped, a
        running one's ``should_abort`` turns true."""
        self.app.job_manager.cancel_job_by_id(queue_id, abort=True)

    def ready(self) -> tuple[bool, str]:
        """The queue answers and at least one `cmpdb worker` heartbeats."""
        try:
            row = self.app.connector.execute_query_one(
                "SELECT count(*) AS live FROM procrastinate_workers "
                "WHERE last_heartbeat > NOW() - make_interval(secs => %(stalled_s)s)",
                stalled_s=STALLED_S,
            )
        except Exception as exc:
            return False, f"the job queue does not answer: {type(exc).__name__}"
        live = int(row["live"]) if row else 0
        if live == 0:
            return False, "no live `cmpdb worker`: queued jobs wait until one starts"
        return True, f"procrastinate queue, {live} live worker(s)"

    def close(self) -> None:
        self.app.close()


def run_worker(database_url: str, *, concurrency: int = 1, wait: bool = True) -> None:
    """Process jobs until stopped (``wait=False``: until the queue is empty), and take over
    the jobs of workers that stopped heartbeating."""
    ensure_schema(database_url)
    try:
        asyncio.run(_work(database_url, concurrency=concurrency, wait=wait))
    except procrastinate.exceptions.ConnectorException as exc:  # a query of the loop itself
        # The database dropped the queue's connections (terminated backends, a restart): as
        # for a lost heartbeat, a temporary failure, worth the supervisor's restart.
        log.critical(
            "cmpdb worker exits (status %d): its job queue failed (%r)", EXIT_HEARTBEAT_LOST, exc
        )
        raise SystemExit(EXIT_HEARTBEAT_LOST) from exc


#: Worker heartbeat period and the silence after which a worker counts as dead [s]: a job
#: whose worker died is running again elsewhere within STALLED_S + TAKEOVER_POLL_S (+ the
#: time to fetch it), well under a minute. A worker that cannot write its heartbeat for
#: LOST_S exits (heartbeat.py): before STALLED_S, so a job never has two live runners.
HEARTBEAT_S = 5.0
STALLED_S = 20.0
LOST_S = 12.0
TAKEOVER_POLL_S = 5.0


async def _work(database_url: str, *, concurrency: int, wait: bool) -> None:
    app = make_app(database_url)
    async with app.open_async():
        worker = TeamWorker(
            app=app,
            queues=[QUEUE],
            concurrency=concurrency,
            wait=wait,
            update_heartbeat_interval=HEARTBEAT_S,
            stalled_worker_timeout=STALLED_S,
            lost_after_s=LOST_S,
        )
        takeover = asyncio.create_task(
            _take_over_stalled_jobs(app, database_url, own=worker.running_job_ids)
        )
        try:
            await worker.run()
        finally:
            takeover.cancel()


async def _take_over_stalled_jobs(
    app: procrastinate.App, database_url: str, *, own: Callable[[], set[int]]
) -> None:
    """Every TAKEOVER_POLL_S: the jobs procrastinate sees as stalled (their worker's heartbeat
    is older than STALLED_S) go back to our queue with ``resume`` and are retried. Never the
    ones this worker runs itself (``own``), whatever its row says: it is alive."""
    while True:
        await asyncio.sleep(TAKEOVER_POLL_S)
        try:
            stalled = await app.job_manager.get_stalled_jobs(
                queue=QUEUE, task_name=TASK, seconds_since_heartbeat=STALLED_S
            )
            for job in stalled:
                if job.id not in own():
                    await _take_over(app, database_url, job)
        except asyncio.CancelledError:
            raise
        except Exception:  # the next round tries again; the worker itself goes on
            log.exception("taking over stalled jobs failed")


async def _take_over(
    app: procrastinate.App, database_url: str, job: procrastinate.jobs.Job
) -> None:
    job_id = int(str(job.task_kwargs["job_id"]))
    worker = f"procrastinate:{job.id}"
    requeued = await asyncio.to_thread(_requeue_for_takeover, database_url, job_id, worker)
    try:
        await app.job_manager.retry_job(job)
    except Exception as exc:  # another worker retried it first: nothing left to do
        log.info("job %s: already taken over (%s)", job_id, exc)
        return
    if requeued:
        log.warning("job %s: its worker stopped heartbeating; taken over", job_id)


def _requeue_for_takeover(database_url: str, job_id: int, worker: str) -> bool:
    from db.engine import Database
    from db.repository.jobs import take_over

    database = Database.connect(database_url)
    try:
        with database.transaction() as session:
            return take_over(session, job_id=job_id, worker=worker)
    finally:
        database.close()


__all__ = ["QUEUE", "TASK", "ProcrastinateRunner", "make_app", "run_worker"]
