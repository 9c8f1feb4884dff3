"""bench.viewer's product path: learn jobs persisted to SQLite, the live view in its own process.

Three processes, as `cmpdb serve` runs them:

- the job: a spawned worker process with the embedded runner's initializer (its niceness,
  ``Settings.job_nice``, and logging) calling ``server.jobs.execute.run_job`` with the
  database URL, so every execution becomes a committed ``job_iterations`` row followed by
  a cancel check (``server.jobs.progress.Progress``), and a converged job stores its TP;
- the view: a spawned process running ``LiveView(DatabaseViewerProvider(database))`` on
  loopback, as ``server.api.viewer_process`` starts it, polling that database. The child
  differs from ``_serve`` there only in answering "how many poses so far" on its pipe;
- this one: it queues the jobs (the params POST /jobs stores), waits, and drains the view's
  websocket as a browser would (one raw client, :func:`drain`, in a thread here).

A round is one arm with no view process at all, then a fresh view process with its client
connected, started and playing the last job before the second arm's clock starts (its
start-up is not a job's cost: in the product it starts with the service), then stopped
(SIGTERM) before the next round.
"""

from __future__ import annotations

import multiprocessing
import os
import statistics
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from pathlib import Path

import numpy as np
import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from bench.service import cpu_seconds, free_port

#: Rounds of (jobs without the view, jobs with it); the figures are medians over rounds.
ROUNDS = 8
#: Each arm learns the 8 coman_arm reaches, one learn job each on the defaults (each
#: converges in 3-7 executions, 30 in all: about 1.5-2 s), this many times over.
REPEATS = 1
LOOPBACK = "127.0.0.1"
START_TIMEOUT_S = 60.0
#: Once the view plays and the client is connected: the client's scene download (the
#: view's first redraw) is start-up too.
SETTLE_S = 0.3


@dataclass
class DrainStats:
    """What the raw client received; ``connected`` is set once its handshake is done."""

    connected: threading.Event = field(default_factory=threading.Event)
    messages: int = 0
    bytes: int = 0


def drain(url: str, stop: threading.Event, stats: DrainStats | None = None) -> None:
    """A websocket client that speaks viser's subprotocol and throws every message away."""
    stats = stats or DrainStats()
    with connect(
        url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None
    ) as ws:
        stats.connected.set()
        while not stop.is_set():
            try:
                message = ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return
            stats.messages += 1
            stats.bytes += len(message)


# -- the view's process -------------------------------------------------------------------
def _serve_view(database_url: str, port: int, conn: Connection) -> None:
    """``server.api.viewer_process._serve``, answering each request with the pose count."""
    from db.engine import Database
    from web_viewer.app import LiveView
    from web_viewer.database import DatabaseViewerProvider

    database = Database.connect(database_url)
    view = LiveView(DatabaseViewerProvider(database), host=LOOPBACK, port=port).start()
    conn.send(view.url)
    try:
        while True:  # until the parent closes the pipe
            conn.recv()
            conn.send((view.pose_updates, view.playback is not None, time.monotonic()))
    except (EOFError, OSError):
        pass
    finally:
        view.stop()
        database.close()


class ViewProcess:
    """The view's process (spawned, as ``server.api.viewer_process.ViewerProcess``)."""

    def __init__(self, database_url: str) -> None:
        context = multiprocessing.get_context("spawn")
        self._conn, child = context.Pipe()
        port = free_port()
        self._process = context.Process(
            target=_serve_view, args=(database_url, port, child), name="bench-viewer", daemon=True
        )
        self._process.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self.stop()
            raise RuntimeError("the live view did not start")
        self._conn.recv()  # its URL
        self.ws_url = f"ws://{LOOPBACK}:{port}"
        assert self._process.pid is not None
        self.pid: int = self._process.pid

    def poses(self) -> tuple[int, bool, float]:
        """(pose updates sent so far, whether it plays a movement, its time.monotonic())."""
        self._conn.send(None)
        answer: tuple[int, bool, float] = self._conn.recv()
        return answer

    def stop(self) -> None:
        """At once (SIGTERM): a graceful stop idles 0.4 s joining the view's threads."""
        self._process.terminate()
        self._process.join(timeout=5.0)
        self._conn.close()


@contextmanager
def watched(database_url: str) -> Iterator[tuple[ViewProcess, DrainStats]]:
    """A fresh view process with one raw client connected, once it plays a movement."""
    view = ViewProcess(database_url)
    stop, stats = threading.Event(), DrainStats()
    client = threading.Thread(target=drain, args=(view.ws_url, stop, stats), daemon=True)
    client.start()
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (stats.connected.is_set() and view.poses()[1]):
            if time.monotonic() > deadline:
                raise RuntimeError("the live view did not play the last job")
            time.sleep(0.02)
        time.sleep(SETTLE_S)
        yield view, stats
    finally:
        stop.set()
        client.join(timeout=2.0)
        view.stop()


# -- the jobs -----------------------------------------------------------------------------
def _timed_jobs(database_url: str, job_ids: list[int]) -> tuple[float, float]:
    """The jobs one after another, as a runner's worker runs them: (wall s, CPU s used)."""
    from server.jobs.execute import run_job

    cpu0, started = os.times(), time.perf_counter()
    for job_id in job_ids:
        status = run_job(database_url, job_id)
        if status != "succeeded":
            raise RuntimeError(f"bench job {job_id}: {status}")
    wall, cpu1 = time.perf_counter() - started, os.times()
    return wall, (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)


def _create_cmps(database_url: str) -> list[int]:
    """The schema, and one untrained CMP per coman_arm reach."""
    from db.engine import Database
    from db.migrate import upgrade
    from db.models import Provenance
    from db.repository.cmps import create_cmp
    from db.repository.robots import ensure_robot
    from server.experiments.reach import reach_offsets_m
    from server.learning.cmp import Cmp
    from server.learning.demos import reach_dmp
    from server.learning.robots import load_robot

    robot = load_robot("coman_arm")
    database = Database.connect(database_url)
    try:
        upgrade(database.engine)
        with database.transaction() as session:
            ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=robot.joint_names)
            return [
                create_cmp(
                    session,
                    robot=robot.name,
                    name=f"reach-{i}",
                    cmp=Cmp(dmp=reach_dmp(robot, offset), tp=None, c=np.asarray(offset[:2])),
                    query_space="goal_offset",
                    provenance=Provenance.ZERO,
                ).id
                for i, offset in enumerate(reach_offsets_m())
            ]
    finally:
        database.close()


def _queue_jobs(database_url: str, cmp_ids: list[int], repeats: int) -> list[int]:
    """Learn jobs with the params POST /jobs stores for ``{"type": "learn", "cmp_id": id}``."""
    from db.engine import Database
    from db.repository.jobs import create_job
    from server.api.schemas.jobs import LearnJobCreate

    def params(cmp_id: int) -> dict[str, object]:
        body = LearnJobCreate.model_validate({"type": "learn", "cmp_id": cmp_id})
        return body.model_dump(exclude_none=True, by_alias=True) | {"robot": "coman_arm"}

    database = Database.connect(database_url)
    try:
        with database.transaction() as session:
            return [
                create_job(session, type="learn", params=params(cmp_id)).id
                for _ in range(repeats)
                for cmp_id in cmp_ids
            ]
    finally:
        database.close()


# -- rounds -------------------------------------------------------------------------------
def _host_busy_s() -> float:
    """CPU time all processes on the host have used since boot, every core [s] (Linux)."""
    with open("/proc/stat") as stat:
        user, nice, system, _idle, _iowait, irq, softirq, steal = stat.readline().split()[1:9]
    ticks = sum(int(v) for v in (user, nice, system, irq, softirq, steal))
    return ticks / os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Arm:
    """One arm of a round: the jobs' wall time, and who used the host's cores meanwhile
    (CPU seconds per wall second of the arm)."""

    learn_s: float
    learner_cores: float  # the job's process: 1 - this is time it waited off a core
    view_cores: float  # the view's process (0 without one)
    client_cores: float  # this process: the raw client (0 without the view)
    other_cores: float  # everything else on the host (other work on a shared machine)
    poses: int = 0  # pose updates the view sent meanwhile
    pose_s: float = 0.0  # over this long, by the view's clock


def _arm(learn: Callable[[], tuple[float, float]], view: ViewProcess | None) -> Arm:
    host0, main0 = _host_busy_s(), time.process_time()
    view0 = cpu_seconds(view.pid) if view else 0.0
    n0, _, t0 = view.poses() if view else (0, True, 0.0)
    wall, learner_cpu = learn()
    n1, _, t1 = view.poses() if view else (0, True, 0.0)
    view_cpu = cpu_seconds(view.pid) - view0 if view else 0.0
    main_cpu = time.process_time() - main0
    other = _host_busy_s() - host0 - learner_cpu - view_cpu - main_cpu
    client = main_cpu if view else 0.0
    return Arm(
        wall, learner_cpu / wall, view_cpu / wall, client / wall, other / wall, n1 - n0, t1 - t0
    )


def measure(rounds: int = ROUNDS, repeats: int = REPEATS) -> tuple[list[Arm], list[Arm]]:
    """``rounds`` rounds, each one arm without the view process and one with it."""
    from server.jobs.worker_process import configure_worker
    from server.settings import Settings

    with (
        tempfile.TemporaryDirectory(prefix="cmpdb-bench-viewer-") as tmp,
        ProcessPoolExecutor(
            max_workers=1,
            mp_context=multiprocessing.get_context("spawn"),  # as the embedded runner's
            initializer=configure_worker,
            initargs=(Settings().job_nice, "WARNING", False),
        ) as worker,
    ):
        url = f"sqlite:///{Path(tmp) / 'viewer.sqlite3'}"
        cmp_ids = _create_cmps(url)

        def learn(n: int = repeats) -> tuple[float, float]:
            return worker.submit(_timed_jobs, url, _queue_jobs(url, cmp_ids, n)).result()

        learn(1)  # warms the worker (imports, model compile); leaves jobs for the view
        without: list[Arm] = []
        with_view: list[Arm] = []
        for _ in range(rounds):
            without.append(_arm(learn, None))
            with watched(url) as (view, _stats):
                with_view.append(_arm(learn, view))
    return without, with_view


def run() -> dict[str, float]:
    without, with_view = measure()
    t_without = statistics.median(arm.learn_s for arm in without)
    t_with = statistics.median(arm.learn_s for arm in with_view)
    ratios = [b.learn_s / a.learn_s - 1.0 for a, b in zip(without, with_view, strict=True)]
    q25, q75 = np.percentile(ratios, [25, 75])
    return {
        "viewer_slowdown": t_with / t_without - 1.0,
        "viewer_learn_s": t_without,
        "viewer_learn_with_s": t_with,
        "viewer_slowdown_iqr": float(q75 - q25),
        "viewer_pose_hz": sum(a.poses for a in with_view) / sum(a.pose_s for a in with_view),
        "viewer_process_cores": statistics.median(arm.view_cores for arm in with_view),
        # time the job waited off a core, with the view minus without (scheduling's share)
        "viewer_learner_offcpu_delta": statistics.median(1 - a.learner_cores for a in with_view)
        - statistics.median(1 - a.learner_cores for a in without),
        "viewer_other_cores": statistics.median(arm.other_cores for arm in without + with_view),
    }
