"""One CmpRuntime's arrays as the compiled step (cmp_step.h's ``cmp::runtime_step``) sees them.

The addresses are taken once: the weights, Q, the motors' limits, the posture spring's
K_q q_0 (the runtime's own arrays, updated in place by both paths), the reference tables and
fixed input buffers the step copies p, p_dot, J, q and q_dot into. A step is then five copies,
a few integer sums for the rows of step k, and one foreign call.
"""

from __future__ import annotations

import ctypes
from typing import Any

import numpy as np

from cmpdb.runtime.errors import OVERFLOW, WatchdogError, name_non_finite
from cmpdb.runtime.gains import RuntimeGains
from cmpdb.runtime.native import BAD_INPUT, DIVERGED, LEARN, SPRING_READY, RuntimeArgs
from cmpdb.runtime.nullspace import PINV_DAMPING_M2
from cmpdb.runtime.reference import Reference
from server.learning.errors import DivergenceError
from server.learning.validation import FloatArray

_F64 = 8  # bytes per float64


def _address(array: np.ndarray) -> int:
    assert array.dtype == np.float64 and array.flags.c_contiguous
    return int(array.ctypes.data)


class CompiledStep:
    """The buffers and the call of one runtime. ``W`` Shape (M, N), ``Q`` Shape (N,) and
    ``kq_q_rest_nm`` Shape (M,) are the runtime's, read (W and Q written) in place: they must
    stay the same arrays, as ``gain_scale`` Shape (N,) must (eq. 10's gain times it: the
    opt-in gain floor, read in place; None: eq. 10 as written). ``tau_max_nm`` Shape (M,) and
    ``decay`` Shape (L, N) are read only (copied where not contiguous)."""

    def __init__(
        self,
        lib: ctypes.CDLL,
        reference: Reference,
        gains: RuntimeGains,
        *,
        W: FloatArray,
        Q: FloatArray,
        tau_max_nm: FloatArray,
        kq_q_rest_nm: FloatArray,
        decay: FloatArray,
        gain_scale: FloatArray | None = None,
    ) -> None:
        M, N = W.shape
        tau_max_nm = np.ascontiguousarray(tau_max_nm, dtype=np.float64)
        self.p = np.zeros(3)
        self.p_dot = np.zeros(3)
        self.J = np.zeros((3, M))
        self.q = np.zeros(M)
        self.q_dot = np.zeros(M)
        #: p_dot of the step before, for K_i's e_ddot (0 before the first step)
        self.p_dot_prev = np.zeros(3)
        self.tau = np.zeros(M)
        self._scratch = np.zeros(2 * M + N)
        # off the grid: the interpolated row and the bases at s(t) are copied here
        self._row = np.zeros(9)
        self._psi_n = np.zeros(N)
        self._psi = np.zeros(N)
        # past the end: the last position held, at rest
        self._hold = np.zeros(9)
        self._hold[:3] = reference.desired[-1, :3]
        self._row_at, self._hold_at = _address(self._row), _address(self._hold)
        self._psi_n_at, self._psi_at = _address(self._psi_n), _address(self._psi)
        self._tables = [
            np.ascontiguousarray(table)
            for table in (reference.desired, reference.psi_normalized, reference.rls_psi, decay)
        ]
        # the addresses below stay valid
        self._kept = (W, Q, tau_max_nm, kq_q_rest_nm, gain_scale)
        self._desired, self._psi_n_table, self._psi_table, self._decay = map(_address, self._tables)
        self._row_bytes, self._basis_bytes = 9 * _F64, N * _F64
        args = RuntimeArgs(
            n_joints=M,
            n_basis=N,
            anti_windup=int(gains.anti_windup),
            nullspace=int(gains.has_nullspace_term),
            kp_n_per_m=gains.kp_n_per_m,
            kd_ns_per_m=gains.kd_ns_per_m,
            kn_nms_per_rad=gains.kn_nms_per_rad,
            ki=gains.ki,
            kq_nm_per_rad=gains.kq_nm_per_rad,
            alpha_t=gains.alpha_t,
            beta_t=gains.beta_t,
            lam=gains.lam,
            rate_per_s=1.0 / reference.dt_s,
            pinv_damping_m2=PINV_DAMPING_M2,
            tau_max_nm=_address(tau_max_nm),
            W=_address(W),
            Q=_address(Q),
            gain_scale=None if gain_scale is None else _address(gain_scale),
            p_m=_address(self.p),
            p_dot_m_s=_address(self.p_dot),
            J=_address(self.J),
            q_rad=_address(self.q),
            q_dot_rad_s=_address(self.q_dot),
            p_dot_prev_m_s=_address(self.p_dot_prev),
            kq_q_rest_nm=_address(kq_q_rest_nm),
            tau_nm=_address(self.tau),
            scratch=_address(self._scratch),
        )
        self._args = args
        self._pointer = ctypes.addressof(args)
        self._call = lib.cmp_runtime_step
        self._reference = reference
        self._ki = gains.ki != 0.0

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
        """One step of CmpRuntime.step at (k, f) of ``Reference.locate``, ``args`` = (t_s, p,
        p_dot, J, q, q_dot) as given, all but t_s as float64 arrays of the right shapes.
        Raises as the numpy path does (WatchdogError past ``max_error_m``); else (||e|| [m],
        the command clipped to the motors), W and Q stepped where ``learn``."""
        np.copyto(self.p, args[1])
        np.copyto(self.p_dot, args[2])
        np.copyto(self.J, args[3])
        np.copyto(self.q, args[4])
        np.copyto(self.q_dot, args[5])
        flags = self.run(
            k, f, within, t, learn=learn, spring_ready=spring_ready, max_error_m=max_error_m
        )
        if flags & (BAD_INPUT | DIVERGED):
            name_non_finite(*args)
            raise DivergenceError(OVERFLOW)
        error = float(self._args.error_m)
        if error > max_error_m:  # the step learned nothing
            raise WatchdogError(error, max_error_m, t)
        if self._ki:
            np.copyto(self.p_dot_prev, args[2])
        return error, self.tau.copy()

    def reset(self) -> None:
        """A new execution: p_dot before its first step is 0 (the engine's: at rest)."""
        self.p_dot_prev[:] = 0.0

    def run(
        self,
        k: int,
        f: float,
        within: bool,
        t_s: float,
        *,
        learn: bool,
        spring_ready: bool,
        max_error_m: float,
    ) -> int:
        """The foreign call at (k, f) on the inputs copied in; its flags."""
        mode = (LEARN if learn and within else 0) | (SPRING_READY if spring_ready else 0)
        if within and f == 0.0:  # on the grid: the rows of step k, in place
            return int(
                self._call(
                    self._pointer,
                    self._desired + k * self._row_bytes,
                    self._psi_n_table + k * self._basis_bytes,
                    self._psi_table + k * self._basis_bytes,
                    self._decay + k * self._basis_bytes,
                    mode,
                    max_error_m,
                )
            )
        if within:
            np.copyto(self._row, self._reference.desired_between(k, f))
        psi_n, psi = self._reference.bases_at(t_s)
        np.copyto(self._psi_n, psi_n)
        np.copyto(self._psi, psi)
        row = self._row_at if within else self._hold_at
        # decay None: lambda where psi > 0, else 1, formed in the step as the numpy one does
        return int(
            self._call(self._pointer, row, self._psi_n_at, self._psi_at, None, mode, max_error_m)
        )
