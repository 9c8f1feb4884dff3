"""Recursive regression of the TP weights (eq. 10-11), one weighted RLS per joint and basis.

    P_ij <- (P_ij - P_ij^2 / (lambda / psi_i + P_ij)) / lambda      (11)
    w_ij <- w_ij + psi_i P_ij eps_j                                  (10)

eps_j is the learning signal of eq. 13, in server/learning/learning_signal.py.

The seed's eq. (11) is garbled; we implement the standard locally weighted RLS form above.
Bases with psi_i < PSI_FLOOR are skipped (neither P nor w change): with psi -> 0, eq. 11
reduces to P / lambda and P would grow without bound while the basis is inactive
(docs/decisions/eq11-standard-form.md).

Eq. 11 never sees the error, only psi(s(t)), and s is time-driven, so the covariance path of
a whole iteration is known in advance. With Q = 1/P, eq. 11 is Q <- lambda Q + psi, i.e.
Q_k = A_k Q_0 + C_k with A, C depending on psi alone: ``IterationSchedule`` precomputes them
once, and ``shared_iteration_gains`` gives psi_i P_i(t+1) of eq. 10 for every step, so that a
per-step loop applies eq. 10-11 exactly at the cost of one multiply-add.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from server.learning.basis import PSI_FLOOR
from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, finite_array

#: The paper's forgetting factor of eq. 11 (RecursiveRegression's default).
LAMBDA = 0.995
#: The learner's default, per 1 ms control step: a memory of dt / (1 - lambda) = 1 s. The
#: ``paper`` preset keeps 0.995.
# why: 0.995 at 1 kHz is a 0.2 s memory, and learning diverges again after converging
# (docs/decisions/lambda-per-step.md)
DEFAULT_LAMBDA = 0.999


@dataclass(frozen=True)
class IterationSchedule:
    """The covariance path of eq. 11 for activations ``psi`` Shape (T, N), from Q_0 = 1/P_0."""

    psi: FloatArray
    lam: float = LAMBDA
    gain_psi: FloatArray = field(init=False, repr=False)  # psi, zeroed where skipped (T, N)
    A: FloatArray = field(init=False, repr=False)  # Q_{k+1} = A[k] Q_0 + C[k]   (T, N)
    C: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        psi = finite_array("psi", self.psi, (None, None))
        active = psi >= PSI_FLOOR
        a = np.where(active, self.lam, 1.0)
        b = np.where(active, psi, 0.0)
        A = np.empty_like(psi)
        C = np.empty_like(psi)
        A_k = np.ones(psi.shape[1])
        C_k = np.zeros(psi.shape[1])
        for k in range(psi.shape[0]):
            A_k = a[k] * A_k
            C_k = a[k] * C_k + b[k]
            A[k], C[k] = A_k, C_k
        for name, value in (("psi", psi), ("gain_psi", b), ("A", A), ("C", C)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)


class RecursiveRegression:
    """Weighted RLS state of a TP: weights ``w`` [N m] and covariances ``P``, Shape (M, N)."""

    def __init__(self, w0: ArrayLike, *, P0: ArrayLike | float = 1.0, lam: float = LAMBDA) -> None:
        self.w = np.array(finite_array("w0", w0, (None, None)), dtype=np.float64)
        P = np.broadcast_to(np.asarray(P0, dtype=np.float64), self.w.shape).copy()
        if not np.all(np.isfinite(P)) or np.any(P <= 0.0):
            raise InvalidInputError("P0", "must be finite and > 0")
        if not 0.0 < lam <= 1.0:
            raise InvalidInputError("lam", f"forgetting factor must lie in (0, 1], got {lam}")
        self.P = P
        self.lam = float(lam)

    def update(self, psi: FloatArray, eps: FloatArray) -> None:
        """One sample of eq. 10-11. ``psi`` Shape (N,) raw activations.

        ``eps`` [N m] is Shape (M,), the learning signal of eq. 13 shared by all bases, or
        Shape (M, N), one residual per basis (locally weighted regression, where basis i
        predicts w_ij on its own).
        """
        active = psi >= PSI_FLOOR
        P = self.P[:, active]
        psi_a = psi[active]
        P = (P - P**2 / (self.lam / psi_a + P)) / self.lam
        self.P[:, active] = P
        eps_a = eps[:, None] if eps.ndim == 1 else eps[:, active]
        self.w[:, active] += psi_a * P * eps_a

    def shared_iteration_gains(self, schedule: IterationSchedule) -> FloatArray:
        """psi_i(t_k) P_i(t_k + 1) for every sample k of an iteration. Shape (T, N).

        Advances P to the end of the iteration. Eq. 10 at sample k is then
        ``w += eps_k[:, None] * gains[k]``, exactly ``update`` applied in order. Eq. 11
        never sees the joint, so P stays equal across joints when P_0 is (the learner's
        case), and one path serves them all.
        """
        if not np.all(self.P[0] == self.P):
            raise InvalidInputError("P", "joints have different covariances")
        if schedule.lam != self.lam:
            raise InvalidInputError("schedule", f"built for lambda {schedule.lam}, not {self.lam}")
        Q0 = 1.0 / self.P[0]
        P_next = 1.0 / (schedule.A * Q0 + schedule.C)  # (T, N)
        self.P = np.tile(P_next[-1], (self.P.shape[0], 1))
        return np.asarray(P_next * schedule.gain_psi)
