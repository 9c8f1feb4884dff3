"""The numbers of one CmpRuntime step in numpy: the reference the compiled step is tested
against, and the path where no compiler is at hand (or ``native=False``, CMPDB_NATIVE=0).

A few numpy calls on arrays of M and N entries, and Python arithmetic on the 3-vectors,
whose numpy calls would cost more than their work. The same numbers as the simulated
engine (server/learning/sim/engine.py, its ``ImpedanceLaw`` and ``RecursiveRegression``), in
the same order: tau_f from the weights before the update, the command clipped to the
motors, and the engine's anti-windup (docs/decisions/anti-windup.md).
"""

from __future__ import annotations

import math
import operator
from typing import Any

import numpy as np

from cmpdb.runtime.errors import OVERFLOW, WatchdogError, name_non_finite
from cmpdb.runtime.gains import RuntimeGains
from cmpdb.runtime.nullspace import damped_solve
from cmpdb.runtime.reference import Reference
from server.learning.errors import DivergenceError
from server.learning.validation import FloatArray


class NumpyStep:
    """One runtime's step in numpy. ``W`` Shape (M, N), ``Q`` Shape (N,) (1 / P of eq. 11),
    ``decay`` Shape (L, N), ``posture`` Shape (3, M) (its last row K_q q_0) and ``gain_scale``
    Shape (N,) (eq. 10's gain times it: the opt-in gain floor; None: eq. 10 as written) are the
    runtime's, W and Q updated in place."""

    def __init__(
        self,
        reference: Reference,
        gains: RuntimeGains,
        *,
        W: FloatArray,
        Q: FloatArray,
        tau_max_nm: FloatArray,
        posture: FloatArray,
        decay: FloatArray,
        gain_scale: FloatArray | None = None,
    ) -> None:
        self._reference = reference
        self.gains = gains
        self._W, self._Q, self._decay = W, Q, decay
        self._scale = gain_scale
        limit = tau_max_nm
        self.tau_max_nm = limit
        self._neg_limit = -limit
        self._limit_w = limit[:, None]  # (M, 1): no weight of joint j past its limit
        self._neg_limit_w = -self._limit_w
        self._limit_list = limit.tolist()
        self._nullspace = gains.has_nullspace_term
        # q and q_dot enter eq. 7 only through its null-space term: check them apart
        self._screen_q = not self._nullspace or gains.kq_nm_per_rad == 0.0
        self._forces = np.empty((2, 3))  # eq. 7's and eq. 13's task-space forces [N]
        # tau_0 = [-K_q, -K_n, 1] . [q; q_dot; K_q q_0]: one product instead of 3 ufuncs
        self._posture = posture
        self._posture_coefficients = np.array([-gains.kq_nm_per_rad, -gains.kn_nms_per_rad, 1.0])
        # before q_0 is known (the first step, q_0 = q) the spring adds 0; 0 q still carries a
        # NaN in q to the command's check
        self._first_coefficients = np.array([0.0, -gains.kn_nms_per_rad, 0.0])
        self.reset()

    def reset(self) -> None:
        """A new execution: p_dot before its first step is 0 (the engine's: at rest)."""
        self._p_dot_prev = (0.0, 0.0, 0.0)

    def step(
        self,
        t: float,
        k: int,
        f: float,
        within: bool,
        args: tuple[Any, ...],
        *,
        learn: bool,
        spring_ready: bool,
        max_error_m: float,
    ) -> tuple[float, FloatArray]:
        """As CompiledStep.step: (||e|| [m], the command clipped to the motors)."""
        ref = self._reference
        _, p, v, Jm, q, qd = args
        if not within:  # past the last step: hold its position, the TP at s(t), no learning
            row = ref.desired[-1].tolist()
            row[3:] = [0.0] * 6
            psi_n, psi = ref.bases_at(t)
        elif f == 0.0:
            row = ref.desired[k].tolist()
            psi_n, psi = ref.psi_normalized[k], ref.rls_psi[k]
        else:
            row = ref.desired_between(k, f).tolist()
            psi_n, psi = ref.bases_at(t)
        g = self.gains
        px, py, pz = p.tolist()
        vx, vy, vz = v.tolist()
        ex, ey, ez = row[0] - px, row[1] - py, row[2] - pz
        edx, edy, edz = row[3] - vx, row[4] - vy, row[5] - vz
        if not math.isfinite(ex + ey + ez + edx + edy + edz):  # NaN or Inf in p or p_dot
            name_non_finite(*args)
        error = math.sqrt(ex * ex + ey * ey + ez * ez)
        kp, kd = g.kp_n_per_m, g.kd_ns_per_m
        fx, fy, fz = kp * ex + kd * edx, kp * ey + kd * edy, kp * ez + kd * edz
        if g.ki != 0.0:  # the acceleration of this step is not known before its torque
            (ax, ay, az), (ux, uy, uz), rate = row[6:9], self._p_dot_prev, 1.0 / ref.dt_s
            fx += g.ki * (ax - (vx - ux) * rate)
            fy += g.ki * (ay - (vy - uy) * rate)
            fz += g.ki * (az - (vz - uz) * rate)
        tau_0 = None
        if self._nullspace:  # N tau_0 = tau_0 - J^T (J J^T + d I)^-1 J tau_0
            tau_0 = self._posture_torque(q, qd, spring_ready)
            yx, yy, yz = damped_solve(Jm.dot(Jm.T).tolist(), Jm.dot(tau_0).tolist())
            fx, fy, fz = fx - yx, fy - yy, fz - yz  # eq. 7's J^T folded into the force
        if self._screen_q and not math.isfinite(float(q.dot(q)) + float(qd.dot(qd))):
            name_non_finite(*args)
        a, b = g.alpha_t, g.beta_t
        forces = self._forces
        forces[0] = fx, fy, fz
        forces[1] = a * ex + b * edx, a * ey + b * edy, a * ez + b * edz  # eq. 13's force
        both = forces.dot(Jm)  # (2, M): J^T of eq. 7's force and of eq. 13's, one product
        tau = both[0]
        tau += self._W.dot(psi_n)  # eq. 8 with w(k)
        if tau_0 is not None:
            tau += tau_0
        eps = both[1]
        flat = both.reshape(-1)  # tau and eps
        if not math.isfinite(flat.dot(flat)):
            name_non_finite(*args)
            if not np.all(np.isfinite(flat)):
                raise DivergenceError(OVERFLOW)
        if error > max_error_m:  # also while holding after the end
            raise WatchdogError(error, max_error_m, t)
        saturated = any(map(operator.gt, map(abs, tau.tolist()), self._limit_list))
        if learn and within:
            self._learn(k if f == 0.0 else -1, psi, eps, tau, saturated)
        self._p_dot_prev = (vx, vy, vz)
        if saturated:  # what the motors apply (the engine's ctrlrange clamps the same)
            return error, np.minimum(np.maximum(tau, self._neg_limit), self.tau_max_nm)
        return error, tau

    def _posture_torque(self, q: FloatArray, qd: FloatArray, spring_ready: bool) -> FloatArray:
        """tau_0 = -K_n q_dot + K_q (q_0 - q) [N m], which eq. 7 projects on the null space."""
        if self.gains.kq_nm_per_rad == 0.0:
            return np.asarray(-self.gains.kn_nms_per_rad * qd)
        rows = self._posture
        rows[0] = q
        rows[1] = qd
        if not spring_ready:  # once per execution; 0 x Inf is the NaN the check wants
            with np.errstate(invalid="ignore"):
                return np.asarray(self._first_coefficients.dot(rows))
        return np.asarray(self._posture_coefficients.dot(rows))

    def _learn(
        self, k: int, psi: FloatArray, eps: FloatArray, tau: FloatArray, saturated: bool
    ) -> None:
        """Eq. 10-11 for step ``k`` (-1: off the grid) with the basis ``psi`` (0 where
        inactive), after the anti-windup of the engine."""
        g = self.gains
        if g.anti_windup and saturated:  # none of the push a saturated motor cannot give
            eps = np.where((np.abs(tau) > self.tau_max_nm) & (eps * tau > 0.0), 0.0, eps)
        Q = self._Q
        Q *= self._decay[k] if k >= 0 else np.where(psi > 0.0, g.lam, 1.0)
        Q += psi
        if self._scale is None:
            self._W += eps[:, None] * (psi / Q)  # eq. 10: w += psi P(k+1) eps
        else:  # the gain floor's factor, in cmp_step.h's order
            self._W += eps[:, None] * (psi / Q * self._scale)
        if g.anti_windup:  # no weight past its motor's limit
            np.minimum(self._W, self._limit_w, out=self._W)
            np.maximum(self._W, self._neg_limit_w, out=self._W)
