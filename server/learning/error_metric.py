"""The tracking error of an execution and its threshold (eq. 14), written once.

    e_p = sum_{j=1..L} ||e(j)||,   e(j) = p_d(j) - p(j)                               (14)

over the L control steps of one execution. The paper learns until e_p < e_c (``learner.py``
decides it on an execution with the TP fixed). The paper gives no value for e_c: here it is
a mean error per step, e_c = L * mean_error_m (``learner.LearningConfig``), so it grows with
the movement's length L.
"""

from __future__ import annotations

import numpy as np

from server.learning.validation import FloatArray


def tracking_error_norm_m(p_d_m: FloatArray, p_m: FloatArray) -> FloatArray:
    """||e(j)|| per step of desired ``p_d_m`` and measured ``p_m``, Shape (L, 3) in one frame.
    Shape (L,) [m]."""
    return np.asarray(np.linalg.norm(p_d_m - p_m, axis=1))


def e_p_m(error_norm_m: FloatArray) -> float:
    """e_p of eq. 14: the per-step error norms ``error_norm_m`` Shape (L,) summed [m]."""
    return float(error_norm_m.sum())


def e_c_m(mean_error_m: float, n_steps: int) -> float:
    """e_c of eq. 14 for an execution of ``n_steps`` steps: L * ``mean_error_m`` [m]."""
    return mean_error_m * n_steps
