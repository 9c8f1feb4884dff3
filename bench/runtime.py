"""The robot-side runtime's cost per control step (cmpdb.runtime, issue 24).

runtime_step_us: one ``CmpRuntime.step`` for 7 joints and 30 TP bases with learning on
(eq. 7 with the null-space damping and posture spring, the TP's eq. 8, eq. 10-13 with the
anti-windup), on the iiwa 14's gains; the inputs are those of a real execution, a 1 s reach
of 14 cm that the engine ran in MuJoCo (its step log), so the numbers are an arm's.
runtime_step_us_no_learning: the same with learning off (playing a TP).
runtime_step_us_median: the median block, with learning. runtime_step_us_wall: the best
block in wall-clock time, with learning (what a loop sees when the host leaves it alone).

As in bench/simulation.py: the host is shared and its speed drifts, so the time is this
process's CPU time over short blocks of BLOCK steps, and the figure is the best of the
blocks (the undisturbed ones); the median says how much the load moved it.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from cmpdb.runtime import CmpRuntime, RuntimeGains
from server.learning.demos import reach_dmp
from server.learning.params import learning_params
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import plans_for
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.step_log import StepLog

BLOCK = 200
BLOCKS = 60


def _inputs() -> tuple[CmpRuntime, CmpRuntime, list[tuple]]:
    robot = load_robot("iiwa14")
    params = learning_params(robot)
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.14, 0.0, 0.0])])
    log = StepLog()
    engine = PerStepEngine(ImpedancePlant(robot, robot.gains["low"]), params.gains, step_log=log)
    regression = RecursiveRegression(np.zeros((robot.dof, plan.n_basis)), lam=params.lam)
    engine.run([plan], [regression], [True])
    q, q_dot, p, J = (log.stack(name)[:, 0] for name in ("q", "q_dot", "p", "J"))
    steps = [
        (float(t), p[k].copy(), J[k] @ q_dot[k], J[k].copy(), q[k].copy(), q_dot[k].copy())
        for k, t in enumerate(plan.times_s)
    ]
    g = robot.gains["low"]
    gains = RuntimeGains(
        kp_n_per_m=g.kp_n_per_m,
        kd_ns_per_m=g.kd_ns_per_m,
        kn_nms_per_rad=g.kn_nms_per_rad,
        kq_nm_per_rad=g.kq_nm_per_rad,
        alpha_t=params.alpha_t,
        beta_t=params.beta_t,
        lam=params.lam,
        anti_windup=True,
    )
    runtimes = [
        CmpRuntime(plan.dmp, tau_max_nm=robot.torque_limit_nm, gains=gains, learn=learn)
        for learn in (True, False)
    ]
    return runtimes[0], runtimes[1], steps


def _block_us(runtime: CmpRuntime, steps: list[tuple], start: int) -> tuple[float, float]:
    """(CPU, wall-clock) time of BLOCK consecutive steps from ``start`` [us per step]."""
    if start == 0:
        runtime.new_execution()
    block = steps[start : start + BLOCK]
    step = runtime.step
    began, began_wall = time.process_time(), time.perf_counter()
    for args in block:
        step(*args)
    cpu, wall = time.process_time() - began, time.perf_counter() - began_wall
    return cpu / len(block) * 1e6, wall / len(block) * 1e6


def run() -> dict[str, float]:
    learning, playing, steps = _inputs()
    starts = list(range(0, len(steps) - BLOCK + 1, BLOCK))
    with_learning, wall, without = [], [], []
    for i in range(BLOCKS):  # the two kinds alternate: a burst of load hits both
        start = starts[i % len(starts)]
        cpu_us, wall_us = _block_us(learning, steps, start)
        with_learning.append(cpu_us)
        wall.append(wall_us)
        without.append(_block_us(playing, steps, start)[0])
    return {
        "runtime_step_us": round(min(with_learning), 2),
        "runtime_step_us_median": round(statistics.median(with_learning), 2),
        "runtime_step_us_wall": round(min(wall), 2),
        "runtime_step_us_no_learning": round(min(without), 2),
    }
