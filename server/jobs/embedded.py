"""Embedded runner: jobs run in worker processes beside the API (the default).

MuJoCo and the learner run in separate processes, so the API's event loop never waits on
them. Progress is in the database after every iteration; a job left running when the
service stopped becomes ``interrupted`` at the next start and can be resumed.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from functools import partial

from db.engine import Database
from db.repository.jobs import interrupt_running, queued_job_ids
from server.jobs.execute import run_job
from server.logs import configure_logging

log = logging.getLogger(__name__)


class EmbeddedRunner:
    """``workers`` processes (spawned: MuJoCo and threads do not survive fork)."""

    def __init__(
        self,
        database_url: str,
        *,
        workers: int = 2,
        nice: int = 0,
        log_level: str = "INFO",
        log_json: bool = False,
    ) -> None:
        self.database_url = database_url
        self.workers = max(1, workers)
        self._initargs = (nice, log_level, log_json)
        self._pool: ProcessPoolExecutor | None = None

    def start(self, database: Database) -> list[int]:
        """Mark jobs a dead runner left as interrupted, then take up the queued ones."""
        with database.transaction() as session:
            interrupted = interrupt_running(session)
            queued = queued_job_ids(session)
        context = multiprocessing.get_context("spawn")
        # Spawned processes start with no logging: they get the service's configuration.
        self._pool = ProcessPoolExecutor(
            max_workers=self.workers,
            mp_context=context,
            initializer=_configure_worker,
            initargs=self._initargs,
        )
        for job_id in queued:
            self.submit(job_id)
        return interrupted

    def submit(self, job_id: int) -> Future[str]:
        if self._pool is None:
            raise RuntimeError("runner not started")
        future = self._pool.submit(run_job, self.database_url, job_id)
        future.add_done_callback(partial(_log_outcome, job_id))
        return future

    def abort(self, queue_id: int) -> None:
        """Nothing to abort: submit gives out no queue ids, and a worker process stops its job
        within one iteration once the job's cancel flag is set (``Progress``)."""
        return None

    def ready(self) -> tuple[bool, str]:
        if self._pool is None:
            return False, "the embedded runner is not started"
        if getattr(self._pool, "_broken", False):  # a worker process died abruptly
            return False, "the embedded worker pool is broken; restart the service"
        return True, f"embedded runner, {self.workers} worker process(es)"

    def close(self) -> None:
        if self._pool is not None:
            # Running jobs die with their processes; the next start marks them interrupted.
            processes = list((getattr(self._pool, "_processes", None) or {}).values())
            self._pool.shutdown(wait=False, cancel_futures=True)
            for process in processes:
                process.terminate()
            self._pool = None


def _configure_worker(nice: int, level: str, json: bool) -> None:
    if nice > 0 and hasattr(os, "nice"):
        os.nice(nice)  # below the API: its requests take the cores first (Settings.job_nice)
    configure_logging(level, json=json)


def _log_outcome(job_id: int, future: Future[str]) -> None:
    if future.cancelled():
        return
    error = future.exception()
    if error is not None:
        log.error("job %s: runner process failed: %r", job_id, error)
    else:
        log.info("job %s: %s", job_id, future.result())
