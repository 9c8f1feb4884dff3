"""What the runtime raises: a NaN or Inf argument, and the watchdog's end of an execution."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from server.learning.errors import CmpError, InvalidInputError

#: DivergenceError's message: a NaN or Inf command from finite inputs.
OVERFLOW = (
    "the command of eq. 7 is not finite for finite inputs: they are beyond the range of "
    "float64 arithmetic"
)
#: The arguments of ``CmpRuntime.step`` in order, as errors name them.
ARGUMENTS = ("t_s", "p_m", "p_dot_m_s", "J", "q_rad", "q_dot_rad_s")


class NonFiniteInputError(InvalidInputError):
    """A step's argument ``field`` holds NaN or Inf; the step did nothing."""

    def __init__(self, field: str) -> None:
        super().__init__(field, "contains NaN or Inf: no command computed, nothing learned")


class WatchdogError(CmpError):
    """The tracking error ||p_d - p|| ``error_m`` [m] passed the bound ``bound_m`` [m] at
    ``t_s`` [s]: the execution is over. The robot's own stop takes over; no command came
    out of that step and it learned nothing. ``CmpRuntime.new_execution`` starts anew."""

    def __init__(self, error_m: float, bound_m: float, t_s: float) -> None:
        super().__init__(
            f"watchdog: tracking error ||p_d - p|| = {error_m * 1e3:.2f} mm at t = {t_s:.4f} s "
            f"exceeds the bound max_error_m = {bound_m * 1e3:.2f} mm; the execution is ended"
        )
        self.error_m = error_m
        self.bound_m = bound_m
        self.t_s = t_s


# The step screens its inputs with a few sums on its way; these say which one was wrong.


def name_time(t_s: Any, t_prev_s: float) -> None:
    """Raise for a time ``t_s`` that is not finite, negative or not after ``t_prev_s``."""
    if not math.isfinite(float(t_s)):
        raise NonFiniteInputError("t_s")
    if float(t_s) < 0.0:
        raise InvalidInputError("t_s", f"must be >= 0 (since the execution began), got {t_s}")
    raise InvalidInputError(
        "t_s", f"must increase: {t_s} after {t_prev_s}; new_execution() starts again at 0"
    )


def name_shape(n_joints: int, *arrays: np.ndarray) -> None:
    """Raise for the first of p, p_dot, J, q, q_dot whose shape is wrong."""
    M = n_joints
    for name, array, shape in zip(
        ARGUMENTS[1:], arrays, ((3,), (3,), (3, M), (M,), (M,)), strict=True
    ):
        if array.shape != shape:
            raise InvalidInputError(name, f"expected shape {shape}, got {array.shape}")


def name_non_finite(*values: Any) -> None:
    """Raise NonFiniteInputError for the first argument holding NaN or Inf, if any."""
    for name, value in zip(ARGUMENTS, values, strict=True):
        if not np.all(np.isfinite(np.asarray(value, dtype=np.float64))):
            raise NonFiniteInputError(name)
