"""The learning signal eps = J^T (alpha_t e + beta_t e_dot) of eq. 13."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, finite


@dataclass(frozen=True)
class LearningGains:
    """alpha_t [N/m] and beta_t [N s/m] of eq. 13 (the paper's 1 and 0.5 are in its units).

    With eps in N m, alpha_t plays the role of a stiffness: eps is the torque a spring of
    alpha_t would add at the end effector. Values of the order of K_p learn in a few
    iterations; much larger ones overshoot (see the divergence test).
    """

    alpha_t: float
    beta_t: float
    #: Beyond the paper (batched engine only): basis i learns from eps a little *later*
    #: than its own time, eps(t + lead_s). The error at t is caused by torque missing
    #: slightly earlier (the arm's lag); a phase lead is the classic iterative-learning-control
    #: remedy and removes the overshoot of the second iteration. 0 = eq. 13 as written.
    lead_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("alpha_t", "beta_t", "lead_s"):
            value = finite(f"learning_gains.{name}", getattr(self, name))
            object.__setattr__(self, name, value)
        if self.lead_s < 0.0:
            raise InvalidInputError("learning_gains.lead_s", "must be >= 0")


def learning_signal(
    J: FloatArray, e_m: FloatArray, e_dot_m_s: FloatArray, gains: LearningGains
) -> FloatArray:
    """eps per step. ``J`` Shape (L, 3, M), errors Shape (L, 3) in J's frame. Shape (L, M)."""
    force = gains.alpha_t * e_m + gains.beta_t * e_dot_m_s
    return np.asarray(np.einsum("lkm,lk->lm", J, force))


def with_lead(eps: FloatArray, lead_steps: int) -> FloatArray:
    """eps shifted ``lead_steps`` earlier, the last value held. Shape (L, M)."""
    if lead_steps <= 0:
        return eps
    lead_steps = min(lead_steps, eps.shape[0] - 1)
    return np.concatenate([eps[lead_steps:], np.repeat(eps[-1:], lead_steps, axis=0)])
