"""One execution a robot posted: checked (every array finite, of the plan's L steps, e_p
equal to eq. 14 over it), stored as an iteration row, and learned from between executions.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from sqlalchemy.orm import Session

from db.iteration import IterationMetrics, IterationTrajectory
from db.repository.jobs import add_iteration
from server.learning.errors import InvalidInputError
from server.learning.hardware import learning_signal, replay_update
from server.learning.kinematics import site_jacobian
from server.learning.params import LearningParams, execution_gain_floor
from server.learning.robots import Robot
from server.learning.sim.plan import ExecutionPlan
from server.learning.tp import ALPHA_S
from server.learning.validation import FloatArray, finite, finite_array

#: Samples of an execution kept in its iteration row (the simulated jobs keep as many).
KEPT_SAMPLES = 200
#: How far a posted e_p may lie from eq. 14 over the posted samples (float rounding).
E_P_RELATIVE_TOLERANCE = 1e-6


def _optional(body: Mapping[str, Any], name: str, shape: tuple[int | None, ...]) -> Any:
    value = body.get(name)
    return None if value is None else finite_array(name, value, shape)


@dataclass(frozen=True, eq=False)
class ExecutionReport:
    """Shapes: ``times_s`` (L,) [s]; ``p_m``, ``p_d_m`` (L, 3) [m], base frame; ``w_end_nm``
    (M, N) [N m]; ``q_rad``, ``q_dot_rad_s`` (L, M) or None; ``contact_force_n`` (L,) [N]
    or None; ``tau_nm`` (L, M) [N m] or None. ``e_p`` [m]: eq. 14."""

    times_s: FloatArray
    p_m: FloatArray
    p_d_m: FloatArray
    e_p: float
    w_end_nm: FloatArray
    q_rad: FloatArray | None
    q_dot_rad_s: FloatArray | None
    contact_force_n: FloatArray | None
    tau_nm: FloatArray | None

    @classmethod
    def from_body(cls, body: Mapping[str, Any], plan: ExecutionPlan, dof: int) -> ExecutionReport:
        """InvalidInputError names the first bad field (NaN, Inf, a shape, e_p)."""
        L = plan.n_steps
        times = finite_array("times_s", body["times_s"], (None,))
        if times.size != L:
            raise InvalidInputError(
                "times_s", f"needs the execution's L = {L} steps, got {times.size}"
            )
        p = finite_array("p_m", body["p_m"], (L, 3))
        p_d = finite_array("p_d_m", body["p_d_m"], (L, 3))
        e_p = finite("e_p", body["e_p"])
        measured = float(np.linalg.norm(p_d - p, axis=1).sum())
        if abs(e_p - measured) > E_P_RELATIVE_TOLERANCE * max(measured, 1e-9):
            raise InvalidInputError(
                "e_p", f"{e_p!r} m is not eq. 14 over the posted samples ({measured!r} m)"
            )
        return cls(
            times_s=times,
            p_m=p,
            p_d_m=p_d,
            e_p=measured,
            w_end_nm=finite_array("w_end", body["w_end"], (dof, plan.n_basis)),
            q_rad=_optional(body, "q", (L, dof)),
            q_dot_rad_s=_optional(body, "q_dot", (L, dof)),
            contact_force_n=_optional(body, "contact_force_n", (L,)),
            tau_nm=_optional(body, "tau_nm", (L, dof)),
        )

    def metrics(self) -> IterationMetrics:
        errors = np.linalg.norm(self.p_d_m - self.p_m, axis=1)
        return IterationMetrics(
            e_p=self.e_p,
            mean_error_m=self.e_p / errors.size,
            max_error_m=float(errors.max()),
            final_error_m=float(errors[-1]),
            peak_torque_nm=0.0 if self.tau_nm is None else float(np.abs(self.tau_nm).max()),
            peak_contact_force_n=0.0
            if self.contact_force_n is None
            else float(self.contact_force_n.max(initial=0.0)),
        )

    def store(
        self,
        session: Session,
        *,
        job_id: int,
        iteration: int,
        plan: ExecutionPlan,
        w_ran: FloatArray,
        w_next: FloatArray,
        learned: bool,
        met: bool,
        converged: bool,
    ) -> None:
        """The execution as an iteration row (``tp_w``: the weights the next one starts from)."""
        n = self.times_s.size
        index = np.unique(np.linspace(0, n - 1, min(n, KEPT_SAMPLES)).astype(np.intp))
        qpos = np.zeros((index.size, 0)) if self.q_rad is None else self.q_rad[index]
        force = None
        if self.contact_force_n is not None and self.contact_force_n.any():
            force = np.maximum.reduceat(self.contact_force_n, index)
        trajectory = IterationTrajectory(
            times_s=self.times_s[index],
            positions_m=self.p_m[index],
            desired_m=self.p_d_m[index],
            qpos=qpos,
            tp_tau_s=plan.tau_s,
            tp_alpha_s=ALPHA_S,
            tp_executed_w=w_ran,
            met=met,
            learned=learned,
            converged=converged,
            contact_force_n=force,
        )
        add_iteration(
            session,
            job_id=job_id,
            iteration=iteration,
            query_index=0,
            query_iteration=iteration,
            metrics=self.metrics(),
            tp_w=w_next.tolist(),
            trajectory=trajectory.to_dict(),
        )


def between_executions_weights(
    report: ExecutionReport,
    robot: Robot,
    plan: ExecutionPlan,
    learning: LearningParams,
    w_ran: FloatArray,
    P: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Eq. 10-11 over the posted execution (the between-executions mode, a deviation): eq.
    13's signal from the posted p and the service's J(q) of the robot's model; e_dot from
    the plan's p_dot_d and J q_dot. Needs the log's q and q_dot."""
    if report.q_rad is None or report.q_dot_rad_s is None:
        field = "q" if report.q_rad is None else "q_dot"
        raise InvalidInputError(field, "required between executions: eq. 13 needs J(q) and q_dot")
    model = robot.make_spec().compile()
    data = mujoco.MjData(model)
    site = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, robot.ee_site))
    L, M = report.q_rad.shape
    J = np.empty((L, 3, M))
    for k in range(L):
        data.qpos[:M] = report.q_rad[k]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        J[k] = site_jacobian(model, data, site)[:, :M]
    p_dot = np.einsum("nij,nj->ni", J, report.q_dot_rad_s)
    eps = learning_signal(learning.gains, report.p_d_m - report.p_m, plan.p_dot_d_m_s - p_dot, J)
    return replay_update(
        w_ran,
        P,
        times_s=report.times_s,
        eps_nm=eps,
        tau_s=plan.tau_s,
        alpha_s=plan.alpha_s,
        lam=learning.lam,
        min_execution_gain=execution_gain_floor(robot.gains["low"].kp_n_per_m, learning),
    )
