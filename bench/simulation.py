"""Simulator-speed figures of the exact engine (eq. 7 + eq. 10-13 every control step).

raw_steps_per_s: a bare Python loop of mj_step on the coman_arm model replaying the motor
torques that a learning execution of a 1 s reach commanded: the simulator's own rate as
Python sees it, on the same motion (MuJoCo's cost depends on it: friction-loss constraints).
exact_steps_per_s_<B>: aggregate controlled steps per second of B reaches learned side by
side on one thread (execution + per-step regression). exact_ratio: B = 8 over raw;
exact_ratio_32: B = 32; exact_single_ratio: B = 1. exact_2thread_speedup: B = 8 on two
threads against one. Every figure is the best of interleaved repeats, so that a burst of
load from other tenants of this shared machine hits each side alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from server.learning.protocols.setup import make_engine, plans_for, reach_dmp, reach_offsets_m
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.engine import ExactEngine
from server.learning.sim.plan import ExecutionPlan

REPEATS = 7
BATCHES = (1, 8, 32)


def _learning_run(engine: ExactEngine, plans: list[ExecutionPlan]) -> Callable[[], object]:
    M = engine.plant.n_joints

    def run() -> object:
        regressions = [RecursiveRegression(np.zeros((M, p.n_basis))) for p in plans]
        return engine.run(plans, regressions, [True] * len(plans))

    return run


def run() -> dict[str, float]:
    robot = load_robot("coman_arm")
    plans = {
        b: plans_for(robot, [reach_dmp(robot, o) for o in reach_offsets_m(b)]) for b in BATCHES
    }
    n_steps = plans[1][0].n_steps
    engines = {b: make_engine(robot, nthread=1) for b in BATCHES}
    engines[-8] = make_engine(robot, nthread=2)
    plans[-8] = plans[8]
    (record,) = engines[1].run(plans[1], [RecursiveRegression(np.zeros((robot.dof, 30)))], [True])
    torques = record.tau_total_nm
    model = engines[1].plant.model
    data = mujoco.MjData(model)

    def raw() -> None:
        mujoco.mj_resetDataKeyframe(model, data, 0)
        for k in range(n_steps):
            data.ctrl[:] = torques[k]
            mujoco.mj_step(model, data)

    work: dict[int, Callable[[], object]] = {0: raw}
    work.update({b: _learning_run(engines[b], plans[b]) for b in engines})
    best = {key: np.inf for key in work}
    try:
        for _ in range(REPEATS):
            for key, job in work.items():
                # Wall time for the two-thread run (its CPU time counts both threads).
                clock = time.perf_counter if key < 0 else time.process_time
                started = clock()
                job()
                best[key] = min(best[key], clock() - started)
    finally:
        for engine in engines.values():
            engine.close()
    raw_rate = n_steps / best[0]
    rate = {b: n_steps * len(plans[b]) / best[b] for b in engines}
    figures = {"raw_steps_per_s": raw_rate}
    for b in BATCHES:
        figures[f"exact_steps_per_s_{b}"] = rate[b]
    figures["exact_ratio"] = rate[8] / raw_rate
    figures["exact_ratio_32"] = rate[32] / raw_rate
    figures["exact_single_ratio"] = rate[1] / raw_rate
    figures["exact_2thread_speedup"] = rate[-8] / rate[8]
    return figures
