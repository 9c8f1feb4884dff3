"""The robot-side runtime's cost per control step (cmpdb.runtime, issue 24).

runtime_step_us: one ``CmpRuntime.step`` on its default path (the compiled step where it
builds, issue 27) for 7 joints and 30 TP bases with learning on (eq. 7 with the null-space
damping and posture spring, the TP's eq. 8, eq. 10-13 with the anti-windup), on the iiwa 14's
gains; the inputs are those of a real execution, a 1 s reach of 14 cm that the engine ran in
MuJoCo (its step log), so the numbers are an arm's. runtime_native: 1 where that default is
the compiled step. runtime_step_us_numpy: the same step on the numpy path, in the same run;
runtime_step_numpy_over_default: their ratio. runtime_step_us_call: the compiled step's one
foreign call alone, inputs already in place (the rest of runtime_step_us is Python: checks,
copies, the time's location, the commit).
runtime_step_us_no_learning: the default path with learning off (playing a TP).
runtime_step_us_median: the median block, with learning. runtime_step_us_wall: the best
block in wall-clock time, with learning (what a loop sees when the host leaves it alone).

As in bench/simulation.py: the host is shared and its speed drifts, so the time is this
process's CPU time over short blocks of BLOCK steps, and the figure is the best of the
blocks (the undisturbed ones); the median says how much the load moved it.
"""

from __future__ import annotations

import math
import statistics
import time

import numpy as np

from cmpdb.runtime import CmpRuntime, RuntimeGains
from cmpdb.runtime.compiled import CompiledStep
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


def _inputs() -> tuple[list[CmpRuntime], list[tuple]]:
    robot = load_robot("iiwa14")
    params = learning_params(robot)
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.14, 0.0, 0.0])])
    log = StepLog()
    engine = PerStepEngine(ImpedancePlant(robot, robot.gains["low"]), params.gains, step_log=log)
    regression = RecursiveRegression(np.zeros((robot.dof, plan.n_basis)), lam=params.lam)
    engine.run([plan], [regression], [True])
    inputs = log.runtime_inputs()
    steps = [
        (float(t), *(np.array(value) for value in inputs[k]))  # own arrays, as a robot's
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
    runtimes = [  # default with learning, default playing, numpy with learning
        CmpRuntime(
            plan.dmp, tau_max_nm=robot.torque_limit_nm, gains=gains, learn=learn, native=native
        )
        for learn, native in ((True, None), (False, None), (True, False))
    ]
    return runtimes, steps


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


def _call_us(runtime: CmpRuntime, steps: list[tuple]) -> float:
    """The compiled step's foreign call alone at step 100, inputs copied in once [us]."""
    compiled = runtime._core
    if not isinstance(compiled, CompiledStep):
        return math.nan
    runtime.new_execution()
    for args in steps[:100]:
        runtime.step(*args)
    t, p, p_dot, J, q, q_dot = steps[100]
    for buffer, value in zip(
        (compiled.p, compiled.p_dot, compiled.J, compiled.q, compiled.q_dot),
        (p, p_dot, J, q, q_dot),
        strict=True,
    ):
        buffer[...] = value
    best = math.inf
    for _ in range(BLOCKS):
        began = time.process_time()
        for _ in range(BLOCK):
            compiled.run(100, 0.0, True, t, learn=True, spring_ready=True, max_error_m=0.1)
        best = min(best, (time.process_time() - began) / BLOCK * 1e6)
    return best


def run() -> dict[str, float]:
    (learning, playing, numpy_learning), steps = _inputs()
    starts = list(range(0, len(steps) - BLOCK + 1, BLOCK))
    with_learning, wall, without, numpy_us = [], [], [], []
    for i in range(BLOCKS):  # the kinds alternate: a burst of load hits all of them
        start = starts[i % len(starts)]
        cpu_us, wall_us = _block_us(learning, steps, start)
        with_learning.append(cpu_us)
        wall.append(wall_us)
        without.append(_block_us(playing, steps, start)[0])
        numpy_us.append(_block_us(numpy_learning, steps, start)[0])
    step_us, step_numpy_us = min(with_learning), min(numpy_us)
    return {
        "runtime_native": float(learning.runs_native),
        "runtime_step_us": round(step_us, 2),
        "runtime_step_us_numpy": round(step_numpy_us, 2),
        "runtime_step_numpy_over_default": round(step_numpy_us / step_us, 2),
        "runtime_step_us_call": round(_call_us(learning, steps), 2),
        "runtime_step_us_median": round(statistics.median(with_learning), 2),
        "runtime_step_us_wall": round(min(wall), 2),
        "runtime_step_us_no_learning": round(min(without), 2),
    }
