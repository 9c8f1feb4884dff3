"""Embedded runner: jobs run in worker processes beside the API (the default).

MuJoCo and the learner run in separate processes, so the API's event loop never waits on
them. Progress is in the database after every iteration; a job left running when the
service stopped becomes ``interrupted`` at the next start and can be resumed.

One supervisor thread owns the worker processes (spawned: MuJoCo and threads do not survive
fork) and the jobs waiting for one. A worker that dies (the OOM killer, a kill -9) costs its
own job only: that job becomes ``interrupted``, its reason naming the signal, and a fresh
process takes the next job. (concurrent.futures' pool, used before, broke for good on such a
death: the job stayed ``running``, /ready said 503 and every later job failed, issue 28.)
Workers end with the service that started them (``parent_death``).
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import threading
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess

from db.engine import Database
from db.models import JobStatus
from db.repository.job_recovery import interrupt_job_of_dead_worker, job_status
from db.repository.jobs import interrupt_running, queued_job_ids
from server.jobs.errors import JobRunnerUnavailableError
from server.jobs.exits import describe_exit
from server.jobs.worker_process import serve_jobs, worker_name

log = logging.getLogger(__name__)
#: A worker that dies before it is set up is started again after this, doubling per
#: failure up to START_RETRY_MAX_S: a broken install must not spawn processes in a loop.
START_RETRY_S = 0.5
START_RETRY_MAX_S = 30.0
#: Failed starts in a row after which /ready says not ready.
START_FAILURES_NOT_READY = 3
#: How long the supervisor sleeps without news [s]; a job's death it could not yet write to
#: the database (the database down) is tried again this often.
IDLE_WAIT_S = 5.0
#: How long close() waits for a terminated worker before it kills it [s].
STOP_TIMEOUT_S = 5.0


@dataclass(eq=False)
class _Worker:
    process: BaseProcess
    conn: Connection
    job_id: int | None = None
    ready: bool = False  # it reported in: imports and setup went through
    pipe_open: bool = True

    @property
    def name(self) -> str:
        """What its jobs' ``worker`` column holds."""
        assert self.process.pid is not None  # started
        return worker_name(self.process.pid)


class EmbeddedRunner:
    """Up to ``workers`` processes; jobs wait in submission order for a free one."""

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
        self._settings = (nice, log_level, log_json)
        self._context = multiprocessing.get_context("spawn")
        self._database: Database | None = None
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # _closing against submit
        self._closing = False
        self._waiting: deque[int] = deque()
        self._wake_r = self._wake_w = -1  # a pipe that wakes the supervisor (from start)
        # The supervisor thread's own, never touched elsewhere:
        self._running: list[_Worker] = []
        # (job, worker, reason, whether a job it never claimed waits again) to write:
        self._unrecorded: list[tuple[int, str, str, bool]] = []
        self._start_failures = 0
        self._next_start_s = 0.0
        self._last_failure = ""

    def start(self, database: Database) -> list[int]:
        """Mark jobs a dead runner left as interrupted, then take up the queued ones."""
        with database.transaction() as session:
            interrupted = interrupt_running(session)
            self._waiting.extend(queued_job_ids(session))
        self._database = database
        self._wake_r, self._wake_w = os.pipe()
        for fd in (self._wake_r, self._wake_w):
            os.set_blocking(fd, False)
        self._thread = threading.Thread(
            target=self._supervise, name="cmpdb-embedded-runner", daemon=True
        )
        self._thread.start()
        return interrupted

    def submit(self, job_id: int) -> None:
        with self._lock:
            if self._thread is None or self._closing or not self._thread.is_alive():
                raise JobRunnerUnavailableError("the embedded runner is not running")
            self._waiting.append(job_id)
        self._wake()

    def abort(self, queue_id: int) -> None:
        """Nothing to abort: submit gives out no queue ids, and a worker process stops its job
        within one iteration once the job's cancel flag is set (``Progress``)."""
        return None

    def ready(self) -> tuple[bool, str]:
        if self._thread is None:
            return False, "the embedded runner is not started"
        if self._closing or not self._thread.is_alive():
            return False, "the embedded runner has stopped"
        if self._start_failures >= START_FAILURES_NOT_READY:
            return False, (
                f"embedded worker processes die before they take a job (the last "
                f"{self._last_failure}); retrying, see the service's log"
            )
        return True, f"embedded runner, {self.workers} worker process(es)"

    def close(self) -> None:
        """Stop the workers; their running jobs die with them, and the next start marks them
        interrupted (jobs still waiting stay queued for it)."""
        with self._lock:
            self._closing = True
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=3 * STOP_TIMEOUT_S)
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                os.close(fd)
        self._wake_r = self._wake_w = -1

    def _wake(self) -> None:
        # OSError: the pipe is full (a wake-up is pending anyway) or closed (it stopped)
        with contextlib.suppress(OSError):
            os.write(self._wake_w, b"\0")

    # The supervisor thread: everything below runs there.

    def _supervise(self) -> None:
        while not self._closing:
            try:
                self._record_deaths()
                self._hand_out()
                self._handle(wait(self._watched(), timeout=self._wait_s()))
            except Exception:  # never let it die: nothing else would run the jobs
                log.exception("embedded runner: supervisor step failed")
                time.sleep(1.0)
        self._stop_workers()

    def _watched(self) -> list[Connection | int]:
        watched: list[Connection | int] = [self._wake_r]
        for worker in self._running:
            watched.append(worker.process.sentinel)
            if worker.pipe_open:
                watched.append(worker.conn)
        return watched

    def _wait_s(self) -> float:
        if self._waiting and len(self._running) < self.workers:
            return max(0.0, min(IDLE_WAIT_S, self._next_start_s - time.monotonic()))
        return IDLE_WAIT_S

    def _hand_out(self) -> None:
        """Waiting jobs to idle workers, then to new ones up to ``workers``."""
        for worker in self._running:
            if worker.job_id is None and self._waiting:
                self._give(worker, self._waiting.popleft())
        while (
            self._waiting
            and len(self._running) < self.workers
            and time.monotonic() >= self._next_start_s
        ):
            self._give(self._start_worker(), self._waiting.popleft())

    def _start_worker(self) -> _Worker:
        # Forked from this thread, which lives as long as the runner: the workers' parent-
        # death signal fires when the thread that forked them ends (parent_death).
        conn, child = self._context.Pipe()
        process = self._context.Process(
            target=serve_jobs,
            args=(child, os.getpid(), self.database_url, *self._settings),
            name="cmpdb-job-worker",
            daemon=True,  # terminated by multiprocessing at exit should close() be skipped
        )
        process.start()
        child.close()
        worker = _Worker(process, conn)
        self._running.append(worker)
        log.info("embedded worker process %d started", process.pid)
        return worker

    def _give(self, worker: _Worker, job_id: int) -> None:
        worker.job_id = job_id
        try:
            worker.conn.send(job_id)
        except OSError:  # it died: its sentinel tells, and the job goes back then
            worker.pipe_open = False

    def _handle(self, ready: Sequence[object]) -> None:
        if self._wake_r in ready:
            while True:
                try:
                    if not os.read(self._wake_r, 4096):
                        break
                except BlockingIOError:
                    break
        for worker in [w for w in self._running if w.conn in ready]:
            self._receive(worker)
        for worker in [w for w in self._running if w.process.sentinel in ready]:
            self._bury(worker)

    def _receive(self, worker: _Worker) -> None:
        try:
            message = worker.conn.recv()
        except (EOFError, OSError):  # it is exiting: its sentinel tells
            worker.pipe_open = False
            return
        if message[0] == "ready":
            worker.ready, self._start_failures = True, 0
        elif message[0] == "done":
            _, job_id, outcome = message
            log.info("job %s: %s", job_id, outcome)
            worker.job_id = None
        elif message[0] == "failed":  # it could not write the job's end: it may be running
            _, job_id, error = message
            reason = f"the worker process (pid {worker.process.pid}) could not write the job's "
            reason += f"progress ({error}); POST .../resume continues it"
            # not run again if it is still queued: its claim failed, and would again
            self._unrecorded.append((job_id, worker.name, reason, False))
            worker.job_id = None

    def _bury(self, worker: _Worker) -> None:
        """A worker process has ended: its job becomes interrupted, or waits again if it
        never started; the next job that waits gets a fresh process."""
        with contextlib.suppress(OSError):  # a "done" sent just before the end
            while worker.pipe_open and worker.conn.poll():
                self._receive(worker)
        worker.process.join(timeout=STOP_TIMEOUT_S)
        self._running.remove(worker)
        worker.conn.close()
        death = describe_exit(worker.process.exitcode)
        pid = worker.process.pid
        if not worker.ready:
            self._start_failures += 1
            delay_s = min(START_RETRY_MAX_S, START_RETRY_S * 2 ** (self._start_failures - 1))
            self._next_start_s = time.monotonic() + delay_s
            self._last_failure = f"{death}"
            log.error(
                "embedded worker process %d %s before it could take a job; next start in %.1f s",
                pid,
                death,
                delay_s,
            )
        if worker.job_id is None:
            if worker.ready:
                log.warning("embedded worker process %d %s while idle", pid, death)
            return
        reason = f"the worker process (pid {pid}) {death}; POST .../resume continues it"
        self._unrecorded.append((worker.job_id, worker.name, reason, True))
        self._record_deaths()

    def _record_deaths(self) -> None:
        """Write the jobs of dead workers (again, until the database takes it)."""
        assert self._database is not None
        while self._unrecorded:
            job_id, name, reason, again = self._unrecorded[0]
            try:
                with self._database.transaction() as session:
                    interrupted = interrupt_job_of_dead_worker(
                        session, job_id=job_id, worker=name, reason=reason
                    )
                    status = None if interrupted else job_status(session, job_id=job_id)
            except Exception:
                log.exception("job %s: its worker died; retrying to record it", job_id)
                return
            self._unrecorded.pop(0)
            if interrupted:
                log.warning("job %s: interrupted: %s", job_id, reason)
            elif again and status == JobStatus.QUEUED.value:  # it died before the claim
                log.warning("job %s: its worker died before it started; it waits again", job_id)
                self._waiting.appendleft(job_id)

    def _stop_workers(self) -> None:
        for worker in self._running:
            worker.process.terminate()
        for worker in self._running:
            worker.process.join(timeout=STOP_TIMEOUT_S)
            if worker.process.is_alive():
                worker.process.kill()
                worker.process.join(timeout=STOP_TIMEOUT_S)
            worker.conn.close()
        self._running.clear()
