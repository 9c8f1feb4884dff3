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
        alpha_t, beta_t = self.gains.alpha_t, self.gains.beta_t
        limit = self.plant.robot.torque_limit_nm
        R_T = self._base_rot.T
        mujoco.mj_setState(model, data, self._home, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(model, data)
        # The covariance path of eq. 11 depends on psi(s(t)) only: take it for the whole
        # iteration up front, so each step applies eq. 10 with one multiply-add.
        step_gains = regression.iteration_gains(plan.schedule) if learn else None
        w = regression.w  # updated in place
        p = np.empty((L, 3))
        p_dot = np.empty((L, 3))
        qpos = np.empty((L, model.nq))
        tau = np.empty((L, M))
        eps = np.empty((L, M))
        jac = np.empty((3, model.nv))
        mujoco.mj_jacSite(model, data, jac, None, site)
        J = R_T @ jac
        null = self._projector(J)
        psi_n = plan.psi_normalized
        for k in range(L):
            data.ctrl[:M] = np.clip(psi_n[k] @ w.T, -limit, limit)
            data.ctrl[M : M + 3] = plan.p_d_m[k]
            data.ctrl[M + 3 : M + 6] = plan.p_dot_d_m_s[k]
            tau_null = null @ (kq * (q_home - data.qpos) - kn * data.qvel)
            data.qfrc_applied[:] = tau_null
            qpos[k] = data.qpos
            mujoco.mj_step(model, data)
            # mj_step evaluated sensors and kinematics at the state of step k, then integrated.
            p[k] = data.sensordata[:3]
            p_dot[k] = data.sensordata[3:6]
            tau[k] = data.sensordata[6 : 6 + M] + tau_null
            mujoco.mj_jacSite(model, data, jac, None, site)
            J = R_T @ jac
            e, e_dot = plan.p_d_m[k] - p[k], plan.p_dot_d_m_s[k] - p_dot[k]
            eps[k] = J.T @ (alpha_t * e + beta_t * e_dot)  # eq. 13
            if step_gains is not None:
                w += step_gains[k] * eps[k][:, None]  # eq. 10
            if k % NULLSPACE_STRIDE == 0:
                null = self._projector(J)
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
