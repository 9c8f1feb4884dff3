"""Cartesian impedance control of eq. 7, written once.

    tau_u = J^T (K_p e + K_d e_dot + K_i e_ddot) - N K_n q_dot + tau_f(s)          (7)
            [+ N K_q (q_0 - q)]      (optional null-space posture spring, K_q = 0 by default)

q_0 is the posture the execution started from (``ExecutionPlan.q0_rad``; home by default):
the spring holds the self-motion where the movement began, so a movement that starts away
from home is not pulled toward home through the null space.

The learning signal of eq. 13 is server/learning/learning_signal.py; ``ImpedanceLaw.command``
computes it in the same product with J^T, the engines' per-step form.

No gravity, friction or inverse-dynamics model. Every engine, test and tool calls these
functions; they are vectorised over a leading batch axis B (one row per simulation) so that a
batch of movements costs one numpy call per term and control step.

Conventions. e = p_d - p, e_dot = p_dot_d - p_dot, e_ddot = p_ddot_d - p_ddot, in the robot's
base frame (== world frame for both shipped robots). The paper writes "+ N K_n q_dot" with a
(negative-definite) gain; we write the damping's sign explicitly, so K_n >= 0 [N m s/rad]
(docs/decisions/impedance-conventions.md).
N = I - J^T (J^+)^T = I - J^+ J is the kinematic null-space projector, J^+ the pseudo-inverse
damped by PINV_DAMPING_M2 (bounded at singular postures, negligible elsewhere): a null-space
torque exerts no static force at the end effector. The motors saturate the *total* command,
as a real drive does: the returned torque is clipped to +-tau_max.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains, signal_force
from server.learning.robots.robot import ImpedanceGains
from server.learning.validation import FloatArray, finite_array

#: Damping of J J^T in the pseudo-inverse [m^2].
# why: bounded N at a singularity, < 1e-4 change elsewhere (docs/decisions/pinv-damping.md)
PINV_DAMPING_M2 = 1e-6
_DAMPING = PINV_DAMPING_M2 * np.eye(3)


@dataclass(frozen=True, eq=False)
class ImpedanceLaw:
    """Eq. 7 for one robot: its gains, home posture ``q_home_rad`` Shape (nv,) and motor limits
    ``tau_max_nm`` Shape (M,) (M == nv: one motor per hinge joint)."""

    gains: ImpedanceGains
    q_home_rad: FloatArray
    tau_max_nm: FloatArray

    def __post_init__(self) -> None:
        q = finite_array("q_home_rad", self.q_home_rad, (None,))
        limit = finite_array("tau_max_nm", self.tau_max_nm, (q.size,))
        if np.any(limit <= 0.0):
            raise InvalidInputError("tau_max_nm", "motor limits must be > 0")
        object.__setattr__(self, "q_home_rad", q)
        object.__setattr__(self, "tau_max_nm", limit)

    @property
    def has_nullspace_term(self) -> bool:
        return self.gains.kn_nms_per_rad != 0.0 or self.gains.kq_nm_per_rad != 0.0

    def torque(
        self,
        J: FloatArray,
        e_m: FloatArray,
        e_dot_m_s: FloatArray,
        q_rad: FloatArray,
        q_dot_rad_s: FloatArray,
        tau_f_nm: FloatArray,
        e_ddot_m_s2: FloatArray | None = None,
        *,
        q_rest_rad: FloatArray | None = None,
    ) -> FloatArray:
        """tau_u of eq. 7, clipped to the motor limits. Shape (B, M) [N m].

        ``J`` Shape (B, 3, nv) [m/rad]; ``e_m``, ``e_dot_m_s`` Shape (B, 3); ``q_rad``,
        ``q_dot_rad_s`` Shape (B, nv); ``tau_f_nm`` Shape (B, M), the TP's output (eq. 8);
        ``e_ddot_m_s2`` Shape (B, 3), needed when K_i != 0; ``q_rest_rad`` Shape (B, nv) or
        (nv,): the posture spring's reference q_0 (default: home).
        """
        tau, _ = self.command(
            J, e_m, e_dot_m_s, q_rad, q_dot_rad_s, tau_f_nm, e_ddot_m_s2, q_rest_rad=q_rest_rad
        )
        return self.saturate(tau)

    def command(
        self,
        J: FloatArray,
        e_m: FloatArray,
        e_dot_m_s: FloatArray,
        q_rad: FloatArray,
        q_dot_rad_s: FloatArray,
        tau_f_nm: FloatArray,
        e_ddot_m_s2: FloatArray | None = None,
        learning: LearningGains | None = None,
        *,
        q_rest_rad: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray | None]:
        """(tau_u of eq. 7 *unclipped*, eps of eq. 13 or None), each Shape (B, M) [N m].

        The engines' per-step form: with ``learning``, the impedance force and eq. 13's
        force share one product with J^T. Saturate tau with :meth:`saturate` (or let the
        motors' ctrlrange do it). ``q_rest_rad``: as in :meth:`torque`.
        """
        g = self.gains
        force = self.impedance_force(e_m, e_dot_m_s, e_ddot_m_s2)
        if learning is None:
            tau, eps = jacobian_transpose_times(J, force) + tau_f_nm, None
        else:
            both = np.empty((e_m.shape[0], 2, 3))  # the two task-space forces, as rows
            both[:, 0] = force
            both[:, 1] = signal_force(e_m, e_dot_m_s, learning)
            tau_eps = np.matmul(both, J)  # (B, 2, nv): J^T f of both forces
            tau, eps = tau_eps[:, 0] + tau_f_nm, tau_eps[:, 1]
        if self.has_nullspace_term:
            tau_0 = -g.kn_nms_per_rad * q_dot_rad_s
            if g.kq_nm_per_rad != 0.0:
                q_0 = self.q_home_rad if q_rest_rad is None else q_rest_rad
                tau_0 = tau_0 + g.kq_nm_per_rad * (q_0 - q_rad)
            tau = tau + nullspace_project(J, tau_0)
        return tau, eps

    def impedance_force(
        self, e_m: FloatArray, e_dot_m_s: FloatArray, e_ddot_m_s2: FloatArray | None = None
    ) -> FloatArray:
        """K_p e + K_d e_dot + K_i e_ddot of eq. 7 [N]. Shape (B, 3)."""
        g = self.gains
        force = g.kp_n_per_m * e_m + g.kd_ns_per_m * e_dot_m_s
        if g.ki != 0.0:
            if e_ddot_m_s2 is None:
                raise InvalidInputError("e_ddot_m_s2", "the acceleration error is needed: K_i != 0")
            force = force + g.ki * e_ddot_m_s2
        return np.asarray(force)

    def saturate(self, tau_nm: FloatArray) -> FloatArray:
        """``tau_nm`` Shape (..., M) clipped to +-tau_max (what the motors apply)."""
        return np.clip(tau_nm, -self.tau_max_nm, self.tau_max_nm)


def jacobian_transpose_times(J: FloatArray, force: FloatArray) -> FloatArray:
    """J^T f per simulation. ``J`` Shape (B, 3, nv), ``force`` Shape (B, 3). Shape (B, nv)."""
    return np.matmul(force[:, None, :], J)[:, 0, :]


def nullspace_project(J: FloatArray, tau_0: FloatArray) -> FloatArray:
    """N tau_0 = tau_0 - J^T (J J^T + d I)^-1 J tau_0. Shapes (B, 3, nv), (B, nv) -> (B, nv).

    Never forms N: two products with J and a batched 3x3 solve.
    """
    JT = J.transpose(0, 2, 1)
    A = np.matmul(J, JT) + _DAMPING
    y = np.linalg.solve(A, np.matmul(J, tau_0[:, :, None]))  # (B, 3, 1)
    return tau_0 - np.matmul(JT, y)[:, :, 0]


def nullspace_projector(J: FloatArray) -> FloatArray:
    """N = I - J^+ J, Shape (nv, nv), for one ``J`` Shape (3, nv) (tests and tools)."""
    J = np.asarray(J, dtype=np.float64)
    eye = np.eye(J.shape[1])
    return np.stack([nullspace_project(J[None], row[None])[0] for row in eye], axis=1)
