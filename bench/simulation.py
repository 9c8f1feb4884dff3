"""Simulator-speed figures of the learning engines (issue 3), all on one model in one process.

raw_steps_per_s: a bare Python loop of mj_step on the coman_arm plant (impedance actuators
included) replaying the controls of a 1 s reach - the simulator's own rate as Python sees it.
batched/online_steps_per_s: simulated steps per second of whole learning iterations
(execution + regression update) of one 1 s reach. batched_2thread_speedup: 8 reaches learned
side by side, 2 threads against 1.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import mujoco
import numpy as np

from server.learning.learner import LearningConfig, learn
from server.learning.protocols.setup import make_engine, plans_for, reach_dmp, reach_offsets_m
from server.learning.robots import load_robot
from server.learning.sim.plant import ImpedancePlant

REPEATS = 5
#: The thread speedup is a ratio of two best-of-N times; more runs make each best reliable.
SPEEDUP_REPEATS = 11


def _best_rate(steps: int, work: Callable[[], object]) -> float:
    """Steps per second of the fastest of REPEATS runs (the least disturbed by other load)."""
    best = np.inf
    for _ in range(REPEATS):
        started = time.perf_counter()
        work()
        best = min(best, time.perf_counter() - started)
    return steps / best


def run() -> dict[str, float]:
    robot = load_robot("coman_arm")
    plans = plans_for(robot, [reach_dmp(robot, offset) for offset in reach_offsets_m(8)])
    n_steps = plans[0].n_steps
    for plan in plans:  # warm the cached bases and covariance schedules outside the timing
        _ = plan.schedule

    plant = ImpedancePlant(robot, robot.gains["low"])
    model, data = plant.model, mujoco.MjData(plant.model)
    state0 = plant.home_state()
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS

    # The same motion as a learning iteration (zero TP, the impedance tracking p_d): how
    # fast MuJoCo steps depends on the motion (friction-loss constraints), not only the model.
    controls = np.zeros((n_steps, model.nu))
    controls[:, robot.dof : robot.dof + 3] = plans[0].p_d_m
    controls[:, robot.dof + 3 : robot.dof + 6] = plans[0].p_dot_d_m_s

    def raw() -> None:
        mujoco.mj_setState(model, data, state0, spec)
        for k in range(n_steps):
            data.ctrl[:] = controls[k]
            mujoco.mj_step(model, data)

    raw_rate = _best_rate(n_steps, raw)
    config = LearningConfig(mean_error_m=1e-9, max_iterations=3)  # never converges: 3 runs
    figures: dict[str, float] = {"raw_steps_per_s": raw_rate}
    for kind in ("batched", "online"):
        with make_engine(robot, kind, nthread=1) as engine:
            rate = _best_rate(3 * n_steps, lambda e=engine: learn(e, plans[:1], config=config))
        figures[f"{kind}_steps_per_s"] = rate
        figures[f"{kind}_ratio"] = rate / raw_rate
    # 1 and 2 threads alternate, so a burst of load from other tenants of this shared machine
    # hits both sides of the ratio alike (in blocks, one burst once gave 1.30 against 1.65-1.94).
    engines = {n: make_engine(robot, "batched", nthread=n) for n in (1, 2)}
    best = {n: np.inf for n in engines}
    try:
        for _ in range(SPEEDUP_REPEATS):
            for n, engine in engines.items():
                started = time.perf_counter()
                learn(engine, plans, config=config)
                best[n] = min(best[n], time.perf_counter() - started)
    finally:
        for engine in engines.values():
            engine.close()
    rates = {n: 3 * n_steps * len(plans) / seconds for n, seconds in best.items()}
    figures["batched_8_targets_1thread_steps_per_s"] = rates[1]
    figures["batched_8_targets_2thread_steps_per_s"] = rates[2]
    figures["batched_2thread_speedup"] = rates[2] / rates[1]
    return figures
