"""What one execution produced, and its metrics (eq. 14, server/learning/error_metric.py)."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from server.learning.error_metric import e_p_m, tracking_error_norm_m
from server.learning.validation import FloatArray


@dataclass(frozen=True, eq=False)
class ExecutionRecord:
    """One execution of L steps. Positions base frame [m]; torques [N m].

    ``p_m`` Shape (L, 3) measured at step k (before its integration; NaN when MuJoCo found
    the simulation unstable); ``tau_total_nm`` Shape (L, M) the motor command of eq. 7 as
    applied (clipped); ``qpos`` Shape (L, nq); ``w_end`` Shape (M, N) the TP weights at the
    end of the execution (equal to the start's when it did not learn);
    ``contact_force_n`` Shape (L,) [N] the magnitude of the net contact force on the robot
    (and what it holds) from the scene during step k, from mj_contactForce (zeros when the
    robot has no scene: ``Robot.environment_bodies`` empty).
    """

    times_s: FloatArray
    p_d_m: FloatArray
    p_m: FloatArray
    qpos: FloatArray
    tau_total_nm: FloatArray
    w_end: FloatArray
    contact_force_n: FloatArray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        if self.contact_force_n.size == 0:
            object.__setattr__(self, "contact_force_n", np.zeros(self.times_s.shape[0]))

    @cached_property
    def error_norm_m(self) -> FloatArray:
        """||e(j)|| per step (eq. 14). Shape (L,) [m]."""
        return tracking_error_norm_m(self.p_d_m, self.p_m)

    @property
    def e_p(self) -> float:
        """e_p = sum_j ||e(j)|| over the L steps of the execution (eq. 14) [m]."""
        return e_p_m(self.error_norm_m)

    @property
    def mean_error_m(self) -> float:
        return float(self.error_norm_m.mean())

    @property
    def max_error_m(self) -> float:
        return float(self.error_norm_m.max())

    @property
    def final_error_m(self) -> float:
        return float(self.error_norm_m[-1])

    @property
    def peak_torque_nm(self) -> FloatArray:
        """Largest |torque| per joint. Shape (M,)."""
        return np.asarray(np.abs(self.tau_total_nm).max(axis=0))

    @property
    def peak_contact_force_n(self) -> float:
        """Largest contact force of the execution [N] (0 without contact)."""
        return float(self.contact_force_n.max()) if self.contact_force_n.size else 0.0

    @property
    def contact_impulse_ns(self) -> float:
        """Integral of the contact force over the execution [N s] (force x step, summed)."""
        dt = float(self.times_s[1] - self.times_s[0]) if self.times_s.size > 1 else 0.0
        return float(self.contact_force_n.sum() * dt)

    def is_finite(self) -> bool:
        return bool(
            np.all(np.isfinite(self.p_m))
            and np.all(np.isfinite(self.tau_total_nm))
            and np.all(np.isfinite(self.w_end))
        )

    def decimation(self, max_points: int = 200) -> FloatArray:
        """Indices of at most ``max_points`` evenly spaced steps, the last one included."""
        n = self.p_m.shape[0]
        stride = max(1, int(np.ceil(n / max_points)))
        return np.unique(np.append(np.arange(0, n, stride), n - 1))
