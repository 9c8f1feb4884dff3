"""Phase systems: the DMP phase x with slow-down feedback (eq. 4), the TP phase s (eq. 9).

Both start at 1 and decay towards 0 over the movement duration tau [s]. The DMP phase can be
slowed down by h >= 0; the TP phase is time-driven and never slowed, because torques do not
scale with time (paper §II-B): a TP is tied to the execution time it was learned for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from server.learning.validation import FloatArray, positive


@dataclass(frozen=True)
class DmpPhase:
    """tau x_dot = -alpha_x x / (1 + h)  (eq. 4)."""

    alpha_x: float = 3.0

    def __post_init__(self) -> None:
        positive("alpha_x", self.alpha_x)

    def x_dot(self, x: float, tau_s: float, h: float = 0.0) -> float:
        return -self.alpha_x * x / (tau_s * (1.0 + h))

    def x_of_time(self, t_s: ArrayLike, tau_s: float) -> FloatArray:
        """Closed form for h = 0: x(t) = exp(-alpha_x t / tau). Shape of ``t_s``."""
        return np.exp(-self.alpha_x * np.asarray(t_s, dtype=np.float64) / tau_s)


@dataclass(frozen=True)
class TorquePhase:
    """tau s_dot = -alpha_s s  (eq. 9), so s(t) = exp(-alpha_s t / tau); never slowed."""

    alpha_s: float = 3.0

    def __post_init__(self) -> None:
        positive("alpha_s", self.alpha_s)

    def s_of_time(self, t_s: ArrayLike, tau_s: float) -> FloatArray:
        return np.exp(-self.alpha_s * np.asarray(t_s, dtype=np.float64) / tau_s)
