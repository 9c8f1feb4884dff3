"""Cost of streaming to the live view: learning time with and without a LiveView fed in-process.

Both arms learn the 8 coman_arm reaches (exact engine) REPEATS times per round; the "with"
arm also builds an IterationFrame per iteration, feeds an InMemoryProvider that a started
LiveView polls, while the view replays poses and one raw websocket client (no browser)
receives and discards every message viser sends. Rounds alternate so drift hits both arms.

Keys: ``viewer_slowdown`` = median t_with / median t_without - 1; ``viewer_pose_hz`` pose
updates per second sent while learning, from the view's first drawn movement on (it runs at
``LiveView.pose_hz`` = 40 when nothing holds it back); ``viewer_learn_s`` and
``viewer_learn_with_s``, the two medians [s].
"""

from __future__ import annotations

import socket
import statistics
import threading
import time

import viser
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from server.learning.learner import LearningConfig, learn
from server.learning.protocols.setup import make_engine, plans_for, reach_dmp, reach_offsets_m
from server.learning.robots import load_robot
from web_viewer import InMemoryProvider, IterationFrame, JobSummary, LiveView

ROUNDS = 5
REPEATS = 4


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _drain(url: str, stop: threading.Event) -> None:
    """A websocket client that speaks viser's subprotocol and throws every message away."""
    with connect(
        url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")], max_size=None
    ) as ws:
        while not stop.is_set():
            try:
                ws.recv(timeout=0.2)
            except TimeoutError:
                continue
            except ConnectionClosed:
                return


def run() -> dict[str, float]:
    robot = load_robot("coman_arm")
    engine = make_engine(robot)
    plans = plans_for(robot, [reach_dmp(robot, offset) for offset in reach_offsets_m()])
    config = LearningConfig()
    provider = InMemoryProvider()
    jobs = iter(range(10**6))

    def learn_once(feed: bool) -> float:
        job_id = f"bench-{next(jobs)}"

        def on_iteration(plan_index, iteration, log):  # what an in-process runner does
            frame = IterationFrame.from_log(
                job_id, plan_index, log, plans[plan_index].p_d_m[::10], final=log.converged
            )
            provider.add(JobSummary(job_id, robot.name, "running", iteration + 1), frame)

        started = time.perf_counter()
        learn(engine, plans, config=config, iter_callback=on_iteration if feed else None)
        return time.perf_counter() - started

    learn_once(False)  # warm caches (model compile, basis tables) outside the timing
    learn_once(True)  # one job in the provider, so each round's view has something to play
    without, with_view = [], []
    pose_updates, pose_time_s = 0, 0.0
    for _ in range(ROUNDS):
        without.append(sum(learn_once(False) for _ in range(REPEATS)))  # no viewer at all
        view = LiveView(provider, port=_free_port()).start()
        stop = threading.Event()
        url = f"ws://127.0.0.1:{view.get_port()}"
        client = threading.Thread(target=_drain, args=(url, stop), daemon=True)
        client.start()
        try:
            # The window opens once the view plays a movement: its first poll and redraw
            # (up to 1 / poll_hz = 0.2 s) are start-up, and no pose is sent before them.
            # Counted from view.start(), they cut the figure to 28-30 Hz of the view's 40 Hz.
            opened = time.monotonic()
            while view.playback is None and time.monotonic() - opened < 10.0:
                time.sleep(0.005)
            n0, t0 = view.pose_updates, time.perf_counter()
            with_view.append(sum(learn_once(True) for _ in range(REPEATS)))
            pose_updates += view.pose_updates - n0
            pose_time_s += time.perf_counter() - t0
        finally:
            stop.set()
            client.join(timeout=2.0)
            view.stop()
    t_without, t_with = statistics.median(without), statistics.median(with_view)
    return {
        "viewer_slowdown": t_with / t_without - 1.0,
        "viewer_pose_hz": pose_updates / pose_time_s,
        "viewer_learn_s": t_without,
        "viewer_learn_with_s": t_with,
    }
