"""Batched engine: each iteration is one open-loop ``mujoco.rollout`` (impedance in MuJoCo)."""

from __future__ import annotations

import queue
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from types import TracebackType

import mujoco
import numpy as np
from mujoco import rollout

from server.learning.errors import InvalidInputError
from server.learning.rls import RecursiveRegression
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.sim.signal import LearningGains, learning_signal, with_lead
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray

#: J is evaluated every JACOBIAN_STRIDE steps and interpolated linearly in between: it varies
#: with q only, and over 4 ms its interpolation error is far below the tracking error that
#: eps weighs, while the per-step Python kinematics would cost as much as the rollout itself.
JACOBIAN_STRIDE = 4


def feedback_scale(plant: ImpedancePlant, gains: LearningGains) -> float | None:
    """alpha_t / K_p when eq. 13's gains are proportional to the impedance's, else None.

    Then eps = (alpha_t / K_p) J^T (K_p e + K_d e_dot) is a fixed fraction of the torque the
    impedance actuators applied, which the joint actuator-torque sensors already recorded:
    feedback-error learning (Kawato [23]), with no Jacobian evaluated after the rollout.
    """
    kp, kd = plant.gains.kp_n_per_m, plant.gains.kd_ns_per_m
    if kd <= 0.0 or gains.alpha_t <= 0.0:
        return None
    scale = gains.alpha_t / kp
    return scale if abs(gains.beta_t / kd - scale) <= 1e-9 * scale else None


class BatchedEngine:
    """Runs B executions per call in C on ``nthread`` threads. A context manager (owns a pool).

    The TP is fixed during an execution and updated afterwards from the whole recorded
    iteration (``learn_from``), which is the vectorised form of eq. 10-11.
    """

    def __init__(self, plant: ImpedancePlant, gains: LearningGains, *, nthread: int = 1) -> None:
        if not plant.nullspace_as_joint_damping:
            raise InvalidInputError("plant", "the batched engine needs K_n as joint damping")
        self.plant = plant
        self.gains = gains
        self.nthread = max(1, int(nthread))
        self._datas = [mujoco.MjData(plant.model) for _ in range(self.nthread)]
        # One MjData per worker for the Jacobians of the recorded states (MuJoCo releases the
        # GIL, so the post-processing of a batch runs in parallel like the rollout itself).
        self._kin: queue.SimpleQueue[mujoco.MjData] = queue.SimpleQueue()
        for _ in range(self.nthread):
            self._kin.put(mujoco.MjData(plant.model))
        self._pool = rollout.Rollout(nthread=self.nthread if self.nthread > 1 else 0)
        self._workers = ThreadPoolExecutor(max_workers=self.nthread) if self.nthread > 1 else None
        self._home = plant.home_state()
        _, base_rot = plant.robot.base_pose
        self._base_rot = np.asarray(base_rot)
        self._feedback_scale = feedback_scale(plant, gains)
        M = plant.n_joints
        limited = plant.model.actuator_ctrllimited[:M].astype(bool)
        ranges = plant.model.actuator_ctrlrange[:M]
        self._motor_lo = np.where(limited, ranges[:, 0], -np.inf)
        self._motor_hi = np.where(limited, ranges[:, 1], np.inf)

    def close(self) -> None:
        self._pool.close()
        if self._workers is not None:
            self._workers.shutdown()

    def __enter__(self) -> BatchedEngine:
        return self

    def __exit__(self, *exc: tuple[type[BaseException], BaseException, TracebackType]) -> None:
        self.close()

    def execute(
        self, plans: Sequence[ExecutionPlan], tps: Sequence[TorquePrimitive]
    ) -> list[ExecutionRecord]:
        """Execute each plan with its TP from the home posture. All plans share one L."""
        if len(plans) != len(tps) or not plans:
            raise InvalidInputError("plans", "needs one TP per plan, and at least one plan")
        n_steps = plans[0].n_steps
        if any(plan.n_steps != n_steps for plan in plans):
            raise InvalidInputError("plans", "a batch must share one duration (same L)")
        model, M = self.plant.model, self.plant.n_joints
        control = np.empty((len(plans), n_steps, model.nu))
        for b, (plan, tp) in enumerate(zip(plans, tps, strict=True)):
            plan.check_tp(tp)
            control[b, :, :M] = plan.feedforward_nm(tp)
            control[b, :, M : M + 3] = plan.p_d_m
            control[b, :, M + 3 : M + 6] = plan.p_dot_d_m_s
        initial = np.tile(self._home, (len(plans), 1))
        state, sensordata = self._pool.rollout(model, self._datas, initial, control)
        jobs = [(plans[b], state[b], sensordata[b], control[b]) for b in range(len(plans))]
        if self._workers is None or len(jobs) == 1:
            return [self._record(*job) for job in jobs]
        return list(self._workers.map(lambda job: self._record(*job), jobs))

    def learn_from(
        self,
        plans: Sequence[ExecutionPlan],
        regressions: Sequence[RecursiveRegression],
        records: Sequence[ExecutionRecord],
    ) -> None:
        """Apply eq. 10-11 over each recorded iteration."""
        for plan, regression, record in zip(plans, regressions, records, strict=True):
            lead_steps = round(self.gains.lead_s / plan.dt_s)
            regression.update_iteration(plan.schedule, with_lead(record.eps_nm, lead_steps))

    def _record(
        self, plan: ExecutionPlan, state: FloatArray, sensors: FloatArray, control: FloatArray
    ) -> ExecutionRecord:
        model, M = self.plant.model, self.plant.n_joints
        nq = model.nq
        # rollout's state[k] is the state after step k; sensors[k] were read at the state
        # before it, the one that p_d[k] is compared with.
        qpos = np.concatenate([self._home[None, 1 : 1 + nq], state[:-1, 1 : 1 + nq]])
        p, p_dot, tau = sensors[:, :3], sensors[:, 3:6], sensors[:, 6 : 6 + M]
        if self._feedback_scale is not None:
            # What the motors applied (MuJoCo clamps ctrl to ctrlrange) leaves the impedance's.
            motor = np.clip(control[:, :M], self._motor_lo, self._motor_hi)
            eps = self._feedback_scale * (tau - motor)
        else:
            J = self._jacobians(qpos)
            eps = learning_signal(J, plan.p_d_m - p, plan.p_dot_d_m_s - p_dot, self.gains)
        return ExecutionRecord(
            times_s=plan.times_s,
            p_d_m=plan.p_d_m,
            p_m=p,
            p_dot_m_s=p_dot,
            qpos=qpos,
            tau_total_nm=tau,
            eps_nm=eps,
        )

    def _jacobians(self, qpos: FloatArray) -> FloatArray:
        """Translational J of the end effector in the base frame. Shape (L, 3, nv)."""
        model, data = self.plant.model, self._kin.get()
        site = self.plant.ee_site_id
        n = qpos.shape[0]
        index = np.unique(np.append(np.arange(0, n, JACOBIAN_STRIDE), n - 1))
        J_at = np.empty((index.size, 3, model.nv))
        jac = np.empty((3, model.nv))
        for row, k in enumerate(index):
            data.qpos[:] = qpos[k]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jac, None, site)
            J_at[row] = self._base_rot.T @ jac
        self._kin.put(data)
        if not np.all(np.isfinite(J_at)):
            return np.full((n, 3, model.nv), np.nan)
        steps = np.arange(n)
        flat = J_at.reshape(index.size, -1)
        out = np.empty((n, flat.shape[1]))
        for col in range(flat.shape[1]):
            out[:, col] = np.interp(steps, index, flat[:, col])
        return out.reshape(n, 3, model.nv)
