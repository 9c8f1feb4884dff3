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

#: P_0 of eq. 11 for which the covariance path stays finite and positive, at every lambda in
#: (0, 1] and every movement length a job runs (60 s, L = 60,000 steps): the smallest and
#: largest normal float64 reciprocals, [2^-1022, 2^1022] = [2.2e-308, 4.5e307]. Why: in
#: Q = 1/P, eq. 11 is Q_k = A_k Q_0 + C_k with 0 <= A_k = lambda^m <= 1 (m: the basis's
#: active steps so far) and PSI_FLOOR <= C_k <= L once the basis is active (C_k = 0 before).
#: With Q_0 in [2^-1022, 2^1022] every Q_k lies in [2^-1022, 2^1022 + L], which rounds back
#: to at most 2^1022 (its spacing there is 2^970, far above L), so P = 1/Q is a positive,
#: normal float, and so is 1/P, the next execution's Q_0. Outside: a P_0 below 1/max_float
#: (5.6e-309) makes Q_0 = inf; once lambda^m underflows to 0 (lambda = 0.5: 1,075 active
#: steps, about 1 s; never within 60 s at lambda >= 0.988) A_k Q_0 = 0 x inf is NaN, and at
#: larger lambda P = 0, which the next execution turns into Q_0 = inf again. A P_0 near
#: max_float (from 1.7976931348623153e308 on) has a subnormal 1/P_0 whose reciprocal rounds
#: to inf: before the basis's first active step P = inf and its gain 0 x inf is NaN.
#: (Measured by bisection over the floats: finite from 5.56268464626801e-309 up to
#: 1.7976931348623151e308, tests/learning/test_p0_range.py.)
P0_RANGE = (float(np.finfo(np.float64).tiny), 1.0 / float(np.finfo(np.float64).tiny))


def check_p0(field: str, value: float) -> float:
    """P_0 of eq. 11 as a float, refused (InvalidInputError naming ``field``) outside
    ``P0_RANGE``, where the covariance path of eq. 11 overflows to inf or NaN."""
    lo, hi = P0_RANGE
    number = float(value)
    if not lo <= number <= hi:  # also refuses NaN
        raise InvalidInputError(
            field,
            f"the initial covariance P_0 must lie in [{lo:.3g}, {hi:.3g}] (beyond, 1/P "
            f"overflows and eq. 11 turns to inf or NaN), got {value!r}",
        )
    return number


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
        lo, hi = P0_RANGE
        p0 = P.ravel()
        inside = (p0 >= lo) & (p0 <= hi)  # NaN is outside
        if not np.all(inside):
            check_p0("P0", float(p0[int(np.argmin(inside))]))
        if not 0.0 < lam <= 1.0:
            raise InvalidInputError("lam", f"forgetting factor must lie in (0, 1], got {lam}")
        self.P = P
        self.lam = float(lam)

    def update(self, psi: FloatArray, eps: FloatArray, scale: FloatArray | None = None) -> None:
        """One sample of eq. 10-11. ``psi`` Shape (N,) raw activations; ``scale`` Shape (N,):
        eq. 10's gain per basis times it (``execution_gain_scale``; None: 1).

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
        gain = psi_a * P if scale is None else psi_a * P * scale[active]
        self.w[:, active] += gain * eps_a

    def shared_iteration_gains(
        self, schedule: IterationSchedule, *, min_execution_gain: float = 0.0
    ) -> FloatArray:
        """psi_i(t_k) P_i(t_k + 1) for every sample k of an iteration. Shape (T, N).

        Advances P to the end of the iteration. Eq. 10 at sample k is then
        ``w += eps_k[:, None] * gains[k]``, exactly ``update`` applied in order. Eq. 11
        never sees the joint, so P stays equal across joints when P_0 is (the learner's
        case), and one path serves them all. ``min_execution_gain`` > 0: each basis's gains
        scaled up to that sum over the iteration (``execution_gain_scale``); P is eq. 11's.
        """
        if not np.all(self.P[0] == self.P):
            raise InvalidInputError("P", "joints have different covariances")
        if schedule.lam != self.lam:
            raise InvalidInputError("schedule", f"built for lambda {schedule.lam}, not {self.lam}")
        Q0 = 1.0 / self.P[0]
        P_next = 1.0 / (schedule.A * Q0 + schedule.C)  # (T, N)
        self.P = np.tile(P_next[-1], (self.P.shape[0], 1))
        gains = P_next * schedule.gain_psi
        return np.asarray(gains * execution_gain_scale(gains.sum(axis=0), min_execution_gain))


def execution_gain_scale(G: ArrayLike, min_execution_gain: float) -> FloatArray:
    """Per basis, the factor that lifts G_i = sum_k psi_i P_i(k+1), one execution's sum of
    eq. 10's gains Shape (N,), to at least ``min_execution_gain`` (1 where G_i is there
    already, or 0: a basis that never learns). Shape (N,).

    With eps constant over basis i's window, eq. 10 moves w_i by G_i eps in one execution.
    The learner's floor is K_p / alpha_t = 1 / r: the TP then takes over at least the
    impedance's own torque K_p J^T e per execution, however much eq. 11 has averaged over
    past executions (docs/decisions/execution-gain-floor.md).
    """
    G = np.asarray(G, dtype=np.float64)
    if min_execution_gain <= 0.0:
        return np.ones_like(G)
    lift = min_execution_gain / np.where(G > 0.0, G, 1.0)
    return np.asarray(np.where(G > 0.0, np.maximum(1.0, lift), 1.0))
