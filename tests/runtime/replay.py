"""Run the simulated engine with its step log, and replay the log through cmpdb.runtime."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cmpdb.runtime import CmpRuntime, RuntimeGains
from server.learning.learning_signal import LearningGains
from server.learning.params import LearningParams
from server.learning.rls import RecursiveRegression
from server.learning.robots import Robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.sim.step_log import StepLog


@dataclass
class Replayed:
    records: list[ExecutionRecord]  # the engine's, one per execution
    torques_nm: list[np.ndarray]  # the runtime's, Shape (L, M) per execution
    weights_nm: list[np.ndarray]  # the runtime's at the end of each execution
    runtime: CmpRuntime
    log: StepLog  # the engine's inputs and unclipped commands
    max_errors_m: list[float]  # the runtime's largest ||e|| per execution
    covariances: list[np.ndarray]  # the runtime's P of eq. 11 after each execution
    plan: ExecutionPlan


def runtime_gains(robot: Robot, params: LearningParams, learning: LearningGains) -> RuntimeGains:
    g = robot.gains["low"]
    return RuntimeGains(
        kp_n_per_m=g.kp_n_per_m,
        kd_ns_per_m=g.kd_ns_per_m,
        kn_nms_per_rad=g.kn_nms_per_rad,
        ki=g.ki,
        kq_nm_per_rad=g.kq_nm_per_rad,
        alpha_t=learning.alpha_t,
        beta_t=learning.beta_t,
        lam=params.lam,
        p0=params.p0,
        anti_windup=params.anti_windup,
        gain_floor=params.gain_floor,
    )


def engine_then_runtime(
    robot: Robot,
    plan: ExecutionPlan,
    params: LearningParams,
    *,
    learning: LearningGains | None = None,
    payload_kg: float = 0.0,
    executions: int = 2,
    max_error_m: float = 0.1,
) -> Replayed:
    """``executions`` learning executions of ``plan`` from a zero TP in MuJoCo, then the
    same per-step inputs (t, p, p_dot = J q_dot as the engine forms it, J, q, q_dot)
    through one runtime, executions in the same order."""
    gains = learning or params.gains
    log = StepLog()
    plant = ImpedancePlant(robot, robot.gains["low"], payload_kg)
    engine = PerStepEngine(
        plant, gains, anti_windup=params.anti_windup, gain_floor=params.gain_floor, step_log=log
    )
    regression = RecursiveRegression(
        np.zeros((robot.dof, plan.n_basis)), P0=params.p0, lam=params.lam
    )
    records = [engine.run([plan], [regression], [True])[0] for _ in range(executions)]
    runtime = CmpRuntime(
        plan.dmp,
        tau_max_nm=robot.torque_limit_nm,
        gains=runtime_gains(robot, params, gains),
        n_basis=plan.n_basis,
        alpha_s=plan.alpha_s,
        dt_s=plan.dt_s,
        max_error_m=max_error_m,
    )
    torques, weights, max_errors, covariances = [], [], [], []
    for run in range(executions):
        runtime.new_execution()
        torques.append(replay(runtime, log, plan, run))
        weights.append(runtime.w_nm)
        max_errors.append(runtime.max_seen_error_m)
        covariances.append(runtime.P)
    return Replayed(records, torques, weights, runtime, log, max_errors, covariances, plan)


def replay(runtime: CmpRuntime, log: StepLog, plan: ExecutionPlan, run: int) -> np.ndarray:
    """The logged execution ``run`` through ``runtime``: its torques, Shape (L, M) [N m]."""
    L = plan.n_steps
    steps = log.runtime_inputs()[run * L : (run + 1) * L]
    return np.array([runtime.step(t, *step) for t, step in zip(plan.times_s, steps, strict=True)])
