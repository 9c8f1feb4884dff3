"""The learning signal of eq. 13, written once.

    eps = J^T (alpha_t e + beta_t e_dot)                                            (13)

e = p_d - p and e_dot = p_dot_d - p_dot in the robot's base frame, as in eq. 7
(server/learning/impedance.py, whose per-step ``ImpedanceLaw.command`` fuses this product
with eq. 7's). Vectorised over a leading batch axis B, one row per simulation. eps drives
the recursive regression of eq. 10-11 (server/learning/rls.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, finite


@dataclass(frozen=True)
class LearningGains:
    """alpha_t [N/m] and beta_t [N s/m] of eq. 13.

    With eps in N m, alpha_t plays the role of a stiffness: eps is the joint torque that a
    spring alpha_t and a damper beta_t at the end effector would add. The paper's alpha_t = 1,
    beta_t = 0.5 are in the units of its robot; their ratio beta_t / alpha_t = 0.5 s is unit-free.
    """

    alpha_t: float
    beta_t: float

    def __post_init__(self) -> None:
        for name in ("alpha_t", "beta_t"):
            value = finite(f"learning.{name}", getattr(self, name))
            if value < 0.0:
                raise InvalidInputError(f"learning.{name}", f"must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)


def signal_force(e_m: FloatArray, e_dot_m_s: FloatArray, gains: LearningGains) -> FloatArray:
    """alpha_t e + beta_t e_dot, the task-space force of eq. 13 [N]. Shape (B, 3)."""
    return np.asarray(gains.alpha_t * e_m + gains.beta_t * e_dot_m_s)


def learning_signal(
    J: FloatArray, e_m: FloatArray, e_dot_m_s: FloatArray, gains: LearningGains
) -> FloatArray:
    """eps of eq. 13. ``J`` Shape (B, 3, M), errors Shape (B, 3) in J's frame. Shape (B, M)."""
    # J^T f as impedance.jacobian_transpose_times forms it; impedance.py imports this module
    # (its fused eq. 7 + eq. 13 step), so the one product is written here rather than imported
    return np.matmul(signal_force(e_m, e_dot_m_s, gains)[:, None, :], J)[:, 0, :]
