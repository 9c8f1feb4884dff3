"""Cartesian impedance controller of eq. 7, with no gravity or inverse-dynamics model.

    tau_u = J^T (K_p e + K_d e_dot + K_i e_ddot) - N K_n q_dot + tau_f(s)        (7)
            [+ N K_q (q_home - q)]   (optional null-space posture spring, K_q = 0 by default)

3-D position task on the end-effector site; e = p_d - p, e_dot = p_dot_d - p_dot,
e_ddot = p_ddot_d - p_ddot. The paper writes "+ N K_n q_dot" with K_n a (negative) gain matrix;
we write the damping sign explicitly so that K_n >= 0 is a damping [N m s/rad].

Frames: J, e, p are in the world frame. Both shipped robots have a fixed, unrotated base at the
world origin, so world == base frame and p_d from the API goes in unchanged; for another robot
convert with :meth:`Robot.base_to_world` first.

Null space: N = I - J^T (J^+)^T = I - J^+ J with J^+ the Moore-Penrose pseudo-inverse
(default). N is a symmetric projector with J N = 0, so (J^+)^T N tau = 0: a null-space torque
exerts no static force at the end effector, and |N tau| <= |tau|. The dynamically consistent
choice J^# = M^-1 J^T (J M^-1 J^T)^-1 (Khatib; ``dynamically_consistent=True``) gives
J M^-1 N = 0, i.e. no instantaneous end-effector acceleration, but its entries scale with
M^-1 and it needs M every step: on the bare menagerie iiwa14 (link 7: 1e-3 kg m^2, no
armature) a 5 N m s/rad damping made it command > 200 N m on joint 1 from a small wrist
velocity. Default: kinematic (bounded, cheaper); both are tested.
K_q (q_home - q) is an optional posture spring projected the same way (ImpedanceGains).
Only hinge joints (nq == nv), as in both shipped robots.
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.robots.robot import ImpedanceGains, Robot
from server.learning.validation import FloatArray

#: Tikhonov term of the 3x3 inverses relative to their trace (plus an absolute floor for
#: J = 0): negligible away from a singularity, and keeps the solve finite at one (the
#: kinematic N's eigenvalues stay in [0, 1] whatever J is).
RCOND = 1e-14
RCOND_FLOOR = 1e-18


def site_jacobian(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> FloatArray:
    """Translational Jacobian of a site, world frame. Shape (3, nv) [m/rad].

    Needs ``data`` after mj_kinematics + mj_comPos (or mj_forward).
    """
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site_id)
    return jacp


def mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> FloatArray:
    """Joint-space inertia M(q). Shape (nv, nv) [kg m^2]; needs mj_forward (or mj_crb)."""
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)  # MuJoCo 4 signature (data.qM is gone)
    return M


def nullspace_projector(J: ArrayLike, *, M: ArrayLike | None = None) -> FloatArray:
    """N = I - J^T (J^#)^T. Shape (nv, nv).

    J Shape (3, nv). ``M=None``: J^# = J^+ = J^T (J J^T)^-1 (Moore-Penrose), N is symmetric
    and J N = 0. With the inertia ``M`` Shape (nv, nv): J^# = M^-1 J^T (J M^-1 J^T)^-1 and
    J M^-1 N = 0 (dynamically consistent). The 3x3 inverse carries a Tikhonov term of
    RCOND x its trace, which only matters at a singularity (keeps N bounded there).
    """
    J = np.asarray(J, dtype=np.float64)
    if M is None:
        JT_sharp = J.T  # (J^#)^T = (J J^T)^-1 J, built below
        A = J @ J.T
    else:
        JT_sharp = np.linalg.solve(np.asarray(M, dtype=np.float64), J.T)  # M^-1 J^T
        A = J @ JT_sharp
    return np.asarray(np.eye(J.shape[1]) - J.T @ (_inv3_regularized(A) @ JT_sharp.T))


def _inv3_regularized(A: FloatArray) -> FloatArray:
    """(A + (RCOND tr A + RCOND_FLOOR) I)^-1 of a 3x3 PSD matrix by its adjugate.

    A quarter of np.linalg.solve's cost on 3x3: this runs once per control step.
    """
    a, b, c, d, e, f, g, h, i = A.ravel().tolist()
    ridge = RCOND * (a + e + i) + RCOND_FLOOR
    a, e, i = a + ridge, e + ridge, i + ridge
    cof = [e * i - f * h, c * h - b * i, b * f - c * e]
    cof += [f * g - d * i, a * i - c * g, c * d - a * f]
    cof += [d * h - e * g, b * g - a * h, a * e - b * d]
    det = a * cof[0] + b * cof[3] + c * cof[6]
    return np.array(cof).reshape(3, 3) / det


class ImpedanceController:
    """Eq. 7 for one robot and gain set. Stateless; call :meth:`torque` once per control step.

    ``dynamically_consistent``: use the inertia-weighted null-space projector instead of the
    kinematic (Moore-Penrose) one. The returned torque is NOT clipped: the caller detects
    saturation with :meth:`Robot.is_saturated` and clips with :meth:`Robot.clip_torque`
    (MuJoCo also clamps ctrl to the motors' ctrlrange).
    """

    def __init__(
        self, robot: Robot, gains: ImpedanceGains, *, dynamically_consistent: bool = False
    ) -> None:
        self.robot = robot
        self.gains = gains
        self.dynamically_consistent = dynamically_consistent
        self._site_ids: dict[int, int] = {}

    def _site_id(self, model: mujoco.MjModel) -> int:
        # The lead's engines compile edited specs: look the site up per model, once.
        key = id(model)
        if key not in self._site_ids:
            self._site_ids[key] = int(
                mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, self.robot.ee_site)
            )
        return self._site_ids[key]

    def task_error(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        p_d_m: ArrayLike,
        p_dot_d_m_s: ArrayLike,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(e Shape (3,) [m], e_dot Shape (3,) [m/s], J Shape (3, nv)), world (== base) frame.

        ``data`` must hold positions/velocities with kinematics evaluated (after mj_forward, or
        after mj_step, whose site_xpos lag qpos by one step; call mj_forward for exact values).
        """
        J = site_jacobian(model, data, self._site_id(model))
        p = data.site_xpos[self._site_id(model)]
        p_dot = J @ data.qvel
        e = np.asarray(p_d_m, dtype=np.float64) - p
        e_dot = np.asarray(p_dot_d_m_s, dtype=np.float64) - p_dot
        return e, e_dot, J

    def ee_acceleration(
        self, model: mujoco.MjModel, data: mujoco.MjData, J: FloatArray
    ) -> FloatArray:
        """p_ddot = J q_ddot + J_dot q_dot from data.qacc (the last evaluated acceleration)."""
        site_id = self._site_id(model)
        jac_dot = np.zeros((3, model.nv))
        mujoco.mj_jacDot(
            model, data, jac_dot, None, data.site_xpos[site_id], int(model.site_bodyid[site_id])
        )
        return np.asarray(J @ data.qacc + jac_dot @ data.qvel)

    def torque(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        p_d_m: ArrayLike,
        p_dot_d_m_s: ArrayLike,
        tau_f_nm: ArrayLike | None,
        p_ddot_d: ArrayLike | None = None,
    ) -> FloatArray:
        """tau_u of eq. 7, Shape (M,) [N m], unclipped.

        ``p_d_m`` Shape (3,) [m], ``p_dot_d_m_s`` Shape (3,) [m/s], world (== base) frame;
        ``tau_f_nm`` Shape (M,) feedforward (None = zero TP); ``p_ddot_d`` Shape (3,) [m/s^2],
        used only when K_i != 0 (the actual acceleration is taken from data.qacc, i.e. the
        previous step: the current one depends on the torque being computed).
        """
        g = self.gains
        e, e_dot, J = self.task_error(model, data, p_d_m, p_dot_d_m_s)
        force_n = g.kp_n_per_m * e + g.kd_ns_per_m * e_dot
        if g.ki != 0.0:
            if p_ddot_d is None:
                raise InvalidInputError("p_ddot_d", "required when gains.ki != 0")
            force_n = force_n + g.ki * (np.asarray(p_ddot_d) - self.ee_acceleration(model, data, J))
        tau = J.T @ force_n
        if g.kn_nms_per_rad != 0.0 or g.kq_nm_per_rad != 0.0:
            M = mass_matrix(model, data) if self.dynamically_consistent else None
            N = nullspace_projector(J, M=M)
            nv = model.nv
            tau_0 = g.kq_nm_per_rad * (self.robot.home_qpos[:nv] - data.qpos[:nv])
            tau = tau + N @ (tau_0 - g.kn_nms_per_rad * data.qvel)
        if tau_f_nm is not None:
            # Cheaper than finite_array: this runs once per control step in the online engine.
            tau_f = np.asarray(tau_f_nm, dtype=np.float64)
            if tau_f.shape != (model.nv,) or not np.isfinite(tau_f).all():
                raise InvalidInputError("tau_f_nm", f"expected {model.nv} finite torques [N m]")
            tau = tau + tau_f
        return np.asarray(tau)
