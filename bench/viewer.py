"""Cost of streaming to the live view: learning time with and without the view running.

Primary, the product path (``bench.viewer_process``): in `cmpdb serve` the view has its own
process (``server.api.viewer_process``) reading the jobs tables, and `cmpdb viewer` is a
process of its own too; the view never shares a process with learning. So the figure is
the wall time of real learn jobs (``run_job``: the 8 coman_arm reaches, one job each on
the defaults, every execution committed to a temporary SQLite database) in the job
worker's process, with a fresh view process polling that database and one raw websocket
client (no browser) receiving and discarding every message viser sends, against the same
jobs with no view process at all. Rounds alternate the two arms (ABAB) so drift hits both.

- ``viewer_slowdown`` = median t_with / median t_without - 1 over ``ROUNDS`` rounds (goal of
  issue 6: <= 0.10); ``viewer_learn_s`` and ``viewer_learn_with_s``, the two medians [s];
  ``viewer_slowdown_iqr``, the interquartile range of the rounds' own t_with / t_without
  (a CPU-bound loop on this 2-core VM runs at 0.9-1.5 times its median speed in episodes
  of seconds with nothing else running: read the median with it).
- ``viewer_pose_hz``: pose updates per second the view process sent while the jobs ran
  (``LiveView.pose_updates``, read on its pipe; it runs at ``LiveView.pose_hz`` = 40 when
  nothing holds it back; goal >= 30).
- ``viewer_process_cores``: the view process's CPU seconds per second of learning (median);
  ``viewer_other_cores``: the same for everything else on the host (a busy shared host);
  ``viewer_learner_offcpu_delta``: the share of the jobs' wall time they spent off a core
  with the view, minus that without (what the view's process takes of the job's core).

Kept for comparison, the in-process figure: a LiveView fed through an InMemoryProvider in
the learner's own process (exact engine, 8 reaches ``INPROCESS_REPEATS`` times per arm,
``INPROCESS_ROUNDS`` rounds, no database), which no product configuration runs. The exact
engine's Python loop per control step holds the GIL, so every wake-up of the view's threads
costs the learner a GIL hand-off. ``viewer_inprocess_slowdown``,
``viewer_inprocess_pose_hz`` (counted from the view's first drawn movement on),
``viewer_inprocess_learn_s`` and ``viewer_inprocess_learn_with_s``, as above.
"""

from __future__ import annotations

import statistics
import threading
import time

from bench import viewer_process
from bench.service import free_port
from bench.viewer_process import drain
from server.experiments.reach import reach_offsets_m
from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig, learn
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from web_viewer import InMemoryProvider, IterationFrame, JobSummary, LiveView

INPROCESS_ROUNDS = 3
INPROCESS_REPEATS = 4


def run() -> dict[str, float]:
    return viewer_process.run() | _inprocess()


def _inprocess() -> dict[str, float]:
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
    for _ in range(INPROCESS_ROUNDS):
        without.append(sum(learn_once(False) for _ in range(INPROCESS_REPEATS)))
        view = LiveView(provider, port=free_port()).start()
        stop = threading.Event()
        url = f"ws://127.0.0.1:{view.get_port()}"
        client = threading.Thread(target=drain, args=(url, stop), daemon=True)
        client.start()
        try:
            # The window opens once the view plays a movement: its first poll and redraw
            # (up to 1 / poll_hz = 0.2 s) are start-up, and no pose is sent before them.
            # Counted from view.start(), they cut the figure to 28-30 Hz of the view's 40 Hz.
            opened = time.monotonic()
            while view.playback is None and time.monotonic() - opened < 10.0:
                time.sleep(0.005)
            n0, t0 = view.pose_updates, time.perf_counter()
            with_view.append(sum(learn_once(True) for _ in range(INPROCESS_REPEATS)))
            pose_updates += view.pose_updates - n0
            pose_time_s += time.perf_counter() - t0
        finally:
            stop.set()
            client.join(timeout=2.0)
            view.stop()
    t_without, t_with = statistics.median(without), statistics.median(with_view)
    return {
        "viewer_inprocess_slowdown": t_with / t_without - 1.0,
        "viewer_inprocess_pose_hz": pose_updates / pose_time_s,
        "viewer_inprocess_learn_s": t_without,
        "viewer_inprocess_learn_with_s": t_with,
    }
