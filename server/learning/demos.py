"""Synthetic demonstrations: minimum-jerk point-to-point movements and the DMPs fitted to
them. They stand in for the paper's kinesthetic teaching; expand jobs build their movements
with them, and so do the experiments."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from server.learning.dmp import Dmp
from server.learning.robots import Robot
from server.learning.validation import FloatArray

REACH_DURATION_S = 1.0
DEMO_RATE_HZ = 1000.0


def min_jerk(times_s: ArrayLike, duration_s: float, p0_m: ArrayLike, p1_m: ArrayLike) -> FloatArray:
    """Minimum-jerk point-to-point positions at ``times_s`` [s]. Shape (n, D) [m]."""
    u = np.clip(np.asarray(times_s, dtype=float) / duration_s, 0.0, 1.0)[:, None]
    p0, p1 = np.asarray(p0_m, dtype=float), np.asarray(p1_m, dtype=float)
    return np.asarray(p0 + (p1 - p0) * (10 * u**3 - 15 * u**4 + 6 * u**5))


def min_jerk_demo(
    p0_m: ArrayLike, p1_m: ArrayLike, duration_s: float, rate_hz: float = DEMO_RATE_HZ
) -> tuple[FloatArray, FloatArray]:
    """A synthetic demonstration: (times [s] Shape (n,), positions [m] Shape (n, 3))."""
    times = np.arange(0.0, duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    return times, min_jerk(times, duration_s, p0_m, p1_m)


def reach_dmp(robot: Robot, offset_m: ArrayLike, duration_s: float = REACH_DURATION_S) -> Dmp:
    """DMP of a minimum-jerk reach from the home end-effector position by ``offset_m``."""
    home = robot.home_ee_position_m()
    times, positions = min_jerk_demo(home, home + np.asarray(offset_m, dtype=float), duration_s)
    return Dmp.fit(times, positions)
