"""What the runtime raises: a NaN or Inf argument, and the watchdog's end of an execution."""

from __future__ import annotations

from server.learning.errors import CmpError, InvalidInputError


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
