"""What a CMP asks for at time t: the DMP's desired motion (eq. 2-6) and the TP's bases (eq. 8-9).

Laid out once per CMP, as the engine's ``ExecutionPlan`` does (server/learning/sim/plan.py):
the DMP integrated at the control period dt over the L steps of an execution, and the TP's
activations at the phase s(t_k) = exp(-alpha_s t_k / tau) of every step. A time on that grid
(within ``SNAP_STEPS`` of a sample) reads its row, the engine's numbers bit for bit; a time
between two samples interpolates the motion linearly and evaluates the bases at s(t).
"""

from __future__ import annotations

import math

import numpy as np

from server.learning.basis import PSI_FLOOR, RbfBasis
from server.learning.dmp import Dmp
from server.learning.phase import TorquePhase
from server.learning.validation import FloatArray, positive

#: A time within this many steps of a sample is that sample (the robot's clock: t = k dt).
SNAP_STEPS = 1e-6


def n_steps(tau_s: float, dt_s: float) -> int:
    """L of eq. 14 for a movement of ``tau_s`` [s] at ``dt_s`` [s]: the engine's count
    (``sim.plan.plan_steps``, which loads MuJoCo with its package; a test keeps them equal)."""
    return max(2, math.ceil(tau_s / dt_s - 1e-9))


class Reference:
    """The tables of one CMP at the control period ``dt_s``, for a TP of ``n_basis`` bases on
    the phase constant ``alpha_s``. Rows are steps k = 0..L-1, at t_k = k dt."""

    def __init__(self, dmp: Dmp, dt_s: float, n_basis: int, alpha_s: float) -> None:
        self.dt_s = positive("dt_s", dt_s)
        self.tau_s = dmp.tau_s
        self.n_steps = n_steps(dmp.tau_s, self.dt_s)
        L = self.n_steps
        traj = dmp.rollout(self.dt_s, duration_s=L * self.dt_s)
        self.times_s = traj.times_s[:L]
        #: (L, 9): p_d [m], p_dot_d [m/s], p_ddot_d [m/s^2] of step k, in the DMP's frame.
        self.desired = np.ascontiguousarray(
            np.concatenate([traj.p_d[:L], traj.p_dot_d[:L], traj.p_ddot_d[:L]], axis=1)
        )
        self.basis = RbfBasis(n_basis, alpha_s)
        self._phase = TorquePhase(alpha_s)
        s = self._phase.s_of_time(self.times_s, self.tau_s)
        #: (L, N): psi_i / sum psi of eq. 8 at s(t_k).
        self.psi_normalized = self.basis.normalized(s)
        psi = self.basis.psi(s)
        #: (L, N): raw psi_i of eq. 10-11, 0 where the basis is inactive (rls.py skips it).
        self.rls_psi = np.where(psi >= PSI_FLOOR, psi, 0.0)
        self._neg_h = -self.basis.h
        self._c = self.basis.c

    def locate(self, t_s: float) -> tuple[int, float]:
        """(k, f): ``t_s`` lies the fraction f of the way from step k to step k + 1 (f = 0
        on a sample). k may pass L - 1: the execution is over."""
        x = t_s / self.dt_s
        k = round(x)
        if abs(x - k) <= SNAP_STEPS:
            return k, 0.0
        k = math.floor(x)
        return k, x - k

    def desired_between(self, k: int, f: float) -> FloatArray:
        """The desired row (9,) interpolated between steps k and k + 1."""
        a, b = self.desired[k], self.desired[k + 1]
        return np.asarray(a + f * (b - a))

    def bases_at(self, t_s: float) -> tuple[FloatArray, FloatArray]:
        """(psi normalized, raw psi zeroed where inactive), each (N,), at s(t) off the grid."""
        s = math.exp(-self._phase.alpha_s * t_s / self.tau_s)
        log_psi = self._neg_h * (s - self._c) ** 2
        psi = np.exp(log_psi)
        # eq. 8 as basis.normalized forms it: exponents shifted by their maximum, so the
        # ratio never underflows to 0/0 far from every centre
        shifted = np.exp(log_psi - log_psi.max())
        return shifted / shifted.sum(), np.where(psi >= PSI_FLOOR, psi, 0.0)
