"""Test helpers shared across the suite (append-only)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def min_jerk(times_s: NDArray[np.float64], duration_s: float, p0_m, p1_m) -> NDArray[np.float64]:
    """Minimum-jerk point-to-point motion from p0 to p1 in ``duration_s``. Shape (n, D) [m]."""
    u = np.clip(np.asarray(times_s) / duration_s, 0.0, 1.0)[:, None]
    p0, p1 = np.asarray(p0_m, dtype=float), np.asarray(p1_m, dtype=float)
    return p0 + (p1 - p0) * (10 * u**3 - 15 * u**4 + 6 * u**5)


def assert_finite(*arrays: NDArray[np.float64]) -> None:
    for array in arrays:
        assert np.all(np.isfinite(array)), "non-finite values"
