"""Online engine: the paper's per-control-step loop, eq. 7 and eq. 10-11 at every step."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.rls import RecursiveRegression
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.sim.signal import LearningGains
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray

#: Damping of the pseudo-inverse in the null-space projector [m^2]: keeps N bounded near
#: singular postures without visibly changing it elsewhere.
PINV_DAMPING = 1e-6
#: N changes with q only; refreshing it every 4 steps (4 ms) is indistinguishable in the
#: tracking and saves a 3x3 inverse per step.
NULLSPACE_STRIDE = 4


class OnlineEngine:
    """One execution at a time in a Python loop; the TP weights change within it.

    K_p e + K_d e_dot still runs through the plant's site actuators (the same J^T as eq. 7
    computes, evaluated by MuJoCo); this loop adds the projected null-space term
    N (K_q (q_home - q) - K_n q_dot), clips the motor torques to their limits, and updates
    the weights after every step from eps (eq. 13) at that step.
    """

    def __init__(self, plant: ImpedancePlant, gains: LearningGains) -> None:
        if plant.nullspace_as_joint_damping:
            raise InvalidInputError("plant", "the online engine projects K_n itself")
        if gains.lead_s > 0.0:
            raise InvalidInputError("learning_gains.lead_s", "the online engine is causal: no lead")
        self.plant = plant
        self.gains = gains
        self._data = mujoco.MjData(plant.model)
        self._home = plant.home_state()
        self._base_rot = np.asarray(plant.robot.base_pose[1])

    def close(self) -> None:
        """Nothing to release; present so both engines are used alike."""

    def __enter__(self) -> OnlineEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def execute(
        self, plans: Sequence[ExecutionPlan], tps: Sequence[TorquePrimitive]
    ) -> list[ExecutionRecord]:
        """Execute without learning (weights fixed)."""
        return [
            self._run(plan, RecursiveRegression(tp.w), learn=False)
            for plan, tp in zip(plans, tps, strict=True)
        ]

    def execute_and_learn(
        self, plans: Sequence[ExecutionPlan], regressions: Sequence[RecursiveRegression]
    ) -> list[ExecutionRecord]:
        return [
            self._run(plan, reg, learn=True) for plan, reg in zip(plans, regressions, strict=True)
        ]

    def _run(
        self, plan: ExecutionPlan, regression: RecursiveRegression, *, learn: bool
    ) -> ExecutionRecord:
        model, data = self.plant.model, self._data
        M, L = self.plant.n_joints, plan.n_steps
        site = self.plant.ee_site_id
        kn = self.plant.gains.kn_nms_per_rad
        kq = self.plant.gains.kq_nm_per_rad
        q_home = self.plant.robot.home_qpos
        R_T = self._base_rot.T
        rotated = not np.allclose(R_T, np.eye(3))
        mujoco.mj_setState(model, data, self._home, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(model, data)
        # The covariance path of eq. 11 depends on psi(s(t)) only: take it for the whole
        # iteration up front, so each step applies eq. 10 with one multiply-add.
        step_gains = regression.iteration_gains(plan.schedule) if learn else None
        w = regression.w  # updated in place
        # Everything that does not depend on the state is laid out before the loop: the
        # impedance set-points per step, and eq. 13's targets weighted by alpha_t, beta_t.
        controls = np.zeros((L, model.nu))
        controls[:, M : M + 3] = plan.p_d_m
        controls[:, M + 3 : M + 6] = plan.p_dot_d_m_s
        weights = np.repeat([self.gains.alpha_t, self.gains.beta_t], 3)
        targets = np.hstack([plan.p_d_m, plan.p_dot_d_m_s]) * weights  # (L, 6)
        ctrl, qfrc, q, qdot, sensors = (
            data.ctrl,
            data.qfrc_applied,
            data.qpos,
            data.qvel,
            data.sensordata,
        )
        recorded = np.empty((L, model.nsensordata))
        qpos = np.empty((L, model.nq))
        tau_null = np.empty((L, model.nv))
        eps = np.empty((L, M))
        jac = np.empty((3, model.nv))
        mujoco.mj_jacSite(model, data, jac, None, site)
        null = self._projector(R_T @ jac)
        psi_n = plan.psi_normalized
        for k in range(L):
            row = controls[k]
            row[:M] = psi_n[k] @ w.T  # MuJoCo clamps the motors to their ctrlrange
            ctrl[:] = row
            # N (K_q (q_home - q) - K_n q_dot) with N from a forward pass <= 4 steps old.
            tau_null[k] = null @ (kq * (q_home - q) - kn * qdot)
            qfrc[:] = tau_null[k]
            qpos[k] = q
            mujoco.mj_step(model, data)
            # mj_step evaluated sensors and kinematics at the state of step k, then integrated.
            recorded[k] = sensors
            mujoco.mj_jacSite(model, data, jac, None, site)
            J = R_T @ jac if rotated else jac
            force = targets[k] - weights * recorded[k, :6]  # alpha_t e, beta_t e_dot
            eps[k] = J.T @ (force[:3] + force[3:])  # eq. 13
            if step_gains is not None:
                w += step_gains[k] * eps[k][:, None]  # eq. 10
            if k % NULLSPACE_STRIDE == 0:
                null = self._projector(J)
        p, p_dot = recorded[:, :3], recorded[:, 3:6]
        tau = recorded[:, 6 : 6 + M] + tau_null[:, :M]
        return ExecutionRecord(
            times_s=plan.times_s,
            p_d_m=plan.p_d_m,
            p_m=p,
            p_dot_m_s=p_dot,
            qpos=qpos,
            tau_total_nm=tau,
            eps_nm=eps,
        )

    @staticmethod
    def _projector(J: FloatArray) -> FloatArray:
        """N = I - J^T J^{+T}, J^+ the damped right pseudo-inverse. Shape (nv, nv)."""
        J_pinv = J.T @ np.linalg.inv(J @ J.T + PINV_DAMPING * np.eye(3))
        return np.asarray(np.eye(J.shape[1]) - J.T @ J_pinv.T)
