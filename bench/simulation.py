"""Simulator-speed figures of the exact engine (eq. 7 + eq. 10-13 every control step).

raw_steps_per_s: a bare Python loop of mj_step on the coman_arm model replaying the motor
torques that the learning executions of the 8 reaches of the reach protocol commanded: the
simulator's own rate as Python sees it, on the same motions (MuJoCo's cost depends on them:
friction-loss constraints). exact_steps_per_s_<B>: aggregate controlled steps per second of
B reaches learned side by side on one thread (execution + per-step regression).
exact_ratio: B = 8 over raw; exact_ratio_32: B = 32; exact_single_ratio: B = 1.
exact_2thread_speedup: B = 8 on two threads against one, both by wall time.

This machine is shared and its speed drifts by 2x over seconds, so every timed unit is
short (one execution of each kind), the kinds alternate, and each figure is the best of
REPEATS: a burst of load hits every side alike and the best times are the undisturbed ones.
CPU time of this process is used for the rates; the two-thread speedup compares wall times
(a two-thread run's CPU time counts both threads), the one-thread side timed by wall clock too,
so that time the process waits for a core counts alike on both sides.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from server.experiments.reach import reach_offsets_m
from server.learning.demos import reach_dmp
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for

REPEATS = 25
BATCHES = (1, 8, 32)


def _learning_run(engine: PerStepEngine, plans: list[ExecutionPlan]) -> Callable[[], object]:
    M = engine.plant.n_joints

    def run() -> object:
        regressions = [RecursiveRegression(np.zeros((M, p.n_basis))) for p in plans]
        return engine.run(plans, regressions, [True] * len(plans))

    return run


def run() -> dict[str, float]:
    robot = load_robot("coman_arm")
    plans = {
        b: plans_for(robot, [reach_dmp(robot, offset) for offset in reach_offsets_m(b)])
        for b in BATCHES
    }
    n_steps = plans[1][0].n_steps
    engines = {b: make_engine(robot, nthread=1) for b in BATCHES}
    engines[-8] = make_engine(robot, nthread=2)
    plans[-8] = plans[8]
    records = _learning_run(engines[8], plans[8])()
    torques = [record.tau_total_nm for record in records]  # type: ignore[attr-defined]
    model = engines[8].plant.model
    data = mujoco.MjData(model)
    home = int(model.key("home").id)

    def raw() -> None:  # the 8 motions, one after another: as many steps as exact B = 8
        for tau in torques:
            mujoco.mj_resetDataKeyframe(model, data, home)
            for k in range(n_steps):
                data.ctrl[:] = tau[k]
                mujoco.mj_step(model, data)

    work: dict[int, Callable[[], object]] = {0: raw}
    work.update({b: _learning_run(engines[b], plans[b]) for b in engines})
    work[-1] = work[8]  # B = 8 on one thread again, by wall clock: the speedup's baseline
    best = {key: np.inf for key in work}
    try:
        for _ in range(REPEATS):
            for key, job in work.items():
                clock = time.perf_counter if key < 0 else time.process_time
                started = clock()
                job()
                best[key] = min(best[key], clock() - started)
    finally:
        for engine in engines.values():
            engine.close()
    raw_rate = 8 * n_steps / best[0]
    rate = {b: n_steps * len(plans[b]) / best[b] for b in BATCHES}
    figures = {"raw_steps_per_s": raw_rate}
    for b in BATCHES:
        figures[f"exact_steps_per_s_{b}"] = rate[b]
    figures["exact_ratio"] = rate[8] / raw_rate
    figures["exact_ratio_32"] = rate[32] / raw_rate
    figures["exact_single_ratio"] = rate[1] / raw_rate
    figures["exact_2thread_speedup"] = best[-1] / best[-8]
    return figures
