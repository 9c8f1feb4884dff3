"""The loop of one embedded worker process: job ids in from the service, outcomes out.

Messages on the pipe, worker to service: ``("ready", pid)`` once it is set up, then
``("done", job_id, outcome)`` per job, or ``("failed", job_id, error)`` when the job's own
database writes failed (it may be left ``running``). Service to worker: a job id, or None to stop. A
closed pipe stops it too: the service has stopped or died.
"""

from __future__ import annotations

import logging
import os
import signal
from multiprocessing.connection import Connection

from server.jobs.execute import run_job
from server.jobs.parent_death import follow_parent
from server.jobs.priority import lower_priority
from server.logs import configure_logging, log_fatal_signals

log = logging.getLogger(__name__)


def worker_name(pid: int) -> str:
    """The ``worker`` column of the jobs that process ``pid`` runs: the supervisor finds the
    job of a dead worker by it."""
    return f"embedded:{pid}"


def serve_jobs(
    conn: Connection,
    parent_pid: int,
    database_url: str,
    nice: int,
    log_level: str,
    log_json: bool,
) -> None:
    """Run the jobs the service sends, one at a time, until it says stop or is gone."""
    follow_parent(parent_pid)
    # Ctrl+C in a terminal reaches the whole process group: stopping the workers is the
    # service's to do (it terminates them when it stops; they die with it otherwise).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    configure_worker(nice, log_level, log_json)
    try:
        conn.send(("ready", os.getpid()))
        while (job_id := conn.recv()) is not None:
            try:
                outcome = run_job(database_url, job_id, worker=worker_name(os.getpid()))
                conn.send(("done", job_id, outcome))
            except Exception as exc:  # run_job's own database writes failed
                log.exception("job %s: runner process failed", job_id)
                conn.send(("failed", job_id, repr(exc)))
    except (EOFError, OSError):  # the service closed its end of the pipe
        return


def configure_worker(nice: int, log_level: str, log_json: bool) -> None:
    """A worker's priority and logging (spawned: it has no logging until configured)."""
    lower_priority(nice)  # below the API: its requests take the cores first
    configure_logging(log_level, json=log_json)  # MuJoCo's warnings included
    log_fatal_signals()
