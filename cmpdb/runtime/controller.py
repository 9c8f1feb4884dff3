"""The robot-side controller: eq. 7 with the TP's feedforward, and eq. 10-13 at every step.

Per control step, from t, p, p_dot, J, q and q_dot of the robot (positions in the DMP's frame,
the robot's base frame):

    e = p_d(t) - p,  e_dot = p_dot_d(t) - p_dot
    tau_u = J^T (K_p e + K_d e_dot + K_i e_ddot) + N (-K_n q_dot + K_q (q_0 - q)) + tau_f(s)  (7)
    tau_f(s) = sum_i psi_i(s) w_i / sum_i psi_i(s)                                        (8)
    eps = J^T (alpha_t e + beta_t e_dot)                                                  (13)
    Q_i <- lambda Q_i + psi_i,  P_i = 1 / Q_i                                             (11)
    w_ij <- w_ij + psi_i P_i eps_j                                                        (10)

the same numbers as the simulated engine (server/learning/sim/engine.py, its ``ImpedanceLaw``
and ``RecursiveRegression``), in the same order: tau_f from the weights before the update,
the command clipped to the motors, and the engine's anti-windup (docs/decisions/
anti-windup.md). Eq. 11 is kept in its reciprocal Q = 1/P, the form rls.py derives its
closed-form schedule from; it is stepped here because a robot's clock, not a plan, decides
which times come. The weights and Q carry over from one execution to the next, as in the
learner.

The numbers come from one of two paths with one interface: where it builds, the compiled
step (compiled.py over cmp_step.h, the header the exact engine's loop shares) in one foreign
call; else, or with ``native=False`` / CMPDB_NATIVE=0, numpy (numpy_step.py). Both agree to
rounding (tests/runtime/test_compiled.py); the checks of shapes and times, the time's
location, the watchdog's end and the state around the numbers are this module's on both
(``make bench``: ``runtime_step_us``, ``runtime_step_us_numpy``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cmpdb.runtime import native as native_core
from cmpdb.runtime.compiled import CompiledStep
from cmpdb.runtime.errors import WatchdogError, name_shape, name_time
from cmpdb.runtime.export import read_export
from cmpdb.runtime.gains import RuntimeGains
from cmpdb.runtime.numpy_step import NumpyStep
from cmpdb.runtime.reference import Reference
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.rls import check_p0, execution_gain_scale
from server.learning.tp import ALPHA_S, TorquePrimitive
from server.learning.validation import FloatArray, finite_array, positive

#: The watchdog's default bound on ||p_d - p|| [m]. Why: 10x the largest error of a first
#: execution (zero TP) of a 14 cm reach on the shipped arms, 9.9 mm (CoMan) and 10.6 mm
#: (iiwa 14; tests/runtime), so only a runaway, a wrong frame or a wrong CMP trips it.
DEFAULT_MAX_ERROR_M = 0.1


class CmpRuntime:
    """One CMP on one robot of M motors, step by step. Not thread-safe: one control loop.

    ``dmp``: the desired motion; ``tau_max_nm`` Shape (M,): the motors' limits [N m];
    ``gains``: eq. 7, 11 and 13; ``w0_nm`` Shape (M, N): the TP's weights to start from
    (zeros by default); ``dt_s``: the control period the DMP is sampled at (the engine's
    timestep); ``learn``: apply eq. 10-13 at every step; ``max_error_m``: the watchdog's
    bound on ||e|| [m]; ``q_rest_rad`` Shape (M,): q_0 of the posture spring (default: q
    at the first step of each execution, where the engine's q_0 is too); ``covariance``
    Shape (N,): eq. 11's P to start from (default: P_0 of the gains), to carry a regression
    over from another process, as the learner carries it from one execution to the next.
    ``native``: the compiled step (None: where it builds and CMPDB_NATIVE is not 0; True:
    required, InvalidInputError where it is unavailable; False: numpy).
    """

    def __init__(
        self,
        dmp: Dmp,
        *,
        tau_max_nm: ArrayLike,
        gains: RuntimeGains,
        w0_nm: ArrayLike | None = None,
        n_basis: int = 30,
        alpha_s: float = ALPHA_S,
        dt_s: float = 1e-3,
        learn: bool = True,
        max_error_m: float = DEFAULT_MAX_ERROR_M,
        q_rest_rad: ArrayLike | None = None,
        covariance: ArrayLike | None = None,
        native: bool | None = None,
    ) -> None:
        limit = finite_array("tau_max_nm", tau_max_nm, (None,))
        if limit.size < 1 or np.any(limit <= 0.0):
            raise InvalidInputError("tau_max_nm", "needs one limit > 0 per motor")
        M = limit.size
        self.reference = Reference(dmp, dt_s, n_basis, alpha_s)
        N = self.reference.basis.n_basis
        w0 = np.zeros((M, N)) if w0_nm is None else finite_array("w0_nm", w0_nm, (M, N))
        self.gains = gains
        self.learn = bool(learn)
        self.max_error_m = positive("max_error_m", max_error_m)
        self.alpha_s = float(alpha_s)
        self.tau_max_nm = limit
        self._W = np.array(w0, dtype=np.float64, order="C")  # (M, N), updated in place
        P = (
            np.full(N, gains.p0)
            if covariance is None
            else finite_array("covariance", covariance, (N,))
        )
        for value in P.tolist():
            check_p0("covariance", value)
        self._Q = 1.0 / P  # (N,): 1 / P of eq. 11, shared by the joints
        # Q_i <- a_i Q_i + b_i per step: a = lambda where the basis is active, else 1
        self._decay = np.where(self.reference.rls_psi > 0.0, gains.lam, 1.0)
        self._fixed_q_rest = (
            None if q_rest_rad is None else finite_array("q_rest_rad", q_rest_rad, (M,))
        )
        # rows q, q_dot (the numpy step's scratch) and K_q q_0 of the posture spring
        self._posture = np.zeros((3, M))
        # eq. 10's gain per basis times this in every step of an execution (the opt-in gain
        # floor, set by new_execution; None in the step where it is off: eq. 10 as written)
        self._scale = np.ones(N)
        self._core = self._numbers(native)
        self.new_execution()

    def _numbers(self, native: bool | None) -> CompiledStep | NumpyStep:
        """The step's numbers: compiled where it loads (``native`` as the constructor's)."""
        lib = None if native is False else native_core.core(respect_switch=native is None)
        if lib is None and native:
            why = native_core.why_unavailable()
            raise InvalidInputError("native", f"the compiled step is unavailable here: {why}")
        if lib is None:
            return NumpyStep(
                self.reference,
                self.gains,
                W=self._W,
                Q=self._Q,
                tau_max_nm=self.tau_max_nm,
                posture=self._posture,
                decay=self._decay,
                gain_scale=self._gain_scale(),
            )
        return CompiledStep(
            lib,
            self.reference,
            self.gains,
            W=self._W,
            Q=self._Q,
            tau_max_nm=self.tau_max_nm,
            kq_q_rest_nm=self._posture[2],
            decay=self._decay,
            gain_scale=self._gain_scale(),
        )

    def _gain_scale(self) -> FloatArray | None:
        """The array the step scales eq. 10's gain by, None where the gain floor is off."""
        return self._scale if self.gains.gain_floor and self.learn else None

    @classmethod
    def from_export(
        cls, source: Any, *, tau_max_nm: ArrayLike, gains: RuntimeGains | None = None, **kwargs: Any
    ) -> CmpRuntime:
        """The CMP of an export (a dict, JSON text or a file's path): its DMP, TP weights and
        gains record; ``gains`` replaces the record (needed for an untrained CMP). Other
        arguments as the constructor's."""
        cmp = read_export(source)
        if gains is None:
            if cmp.gains is None:
                raise InvalidInputError("gains", "the CMP has no gains record: give gains=")
            gains = RuntimeGains.from_record(cmp.gains)
        if cmp.tp is not None:
            if not math.isclose(cmp.tp.tau_s, cmp.dmp.tau_s):
                raise InvalidInputError(
                    "tp.tau_s", f"{cmp.tp.tau_s} s, the DMP's is {cmp.dmp.tau_s} s"
                )
            kwargs.setdefault("w0_nm", cmp.tp.w)
            kwargs.setdefault("n_basis", cmp.tp.n_basis)
            kwargs.setdefault("alpha_s", cmp.tp.alpha_s)
        return cls(cmp.dmp, tau_max_nm=tau_max_nm, gains=gains, **kwargs)

    # -- the execution -------------------------------------------------------------------

    def new_execution(self) -> None:
        """Start the next execution at t = 0; the weights and covariances carry over."""
        self._t_prev = -math.inf
        self._core.reset()  # the engine's p_dot before step 0: at rest
        self._q_rest = self._fixed_q_rest
        if self._q_rest is not None:
            self._posture[2] = self.gains.kq_nm_per_rad * self._q_rest
        self._trip: WatchdogError | None = None
        self._finished = False
        self._scale[:] = self._execution_gain_scale()  # the step's gain_scale, in place
        self.e_p_m = 0.0  # eq. 14 so far: sum of ||e|| over the steps within the execution
        self.steps = 0  # steps within the execution (at most L)
        self.max_seen_error_m = 0.0

    def _execution_gain_scale(self) -> FloatArray:
        """Per basis, the factor that lifts this execution's sum of eq. 10's gains
        psi_i P_i(k+1) over the plan's steps to at least K_p / alpha_t (the engine's
        ``rls.execution_gain_scale``; eq. 11's path is known before the execution). Shape (N,)."""
        floor = self.gains.min_execution_gain
        if floor <= 0.0 or not self.learn:
            return np.ones(self._Q.size)
        Q = self._Q.copy()
        G = np.zeros(Q.size)
        for decay, psi in zip(self._decay, self.reference.rls_psi, strict=True):
            Q = Q * decay + psi
            G += psi / Q
        return execution_gain_scale(G, floor)

    @property
    def state(self) -> str:
        """``ready`` (no step yet), ``running``, ``finished`` (past the last of the L steps:
        holding the goal, not learning) or ``tripped`` (ended by the watchdog)."""
        if self._trip is not None:
            return "tripped"
        if self._finished:
            return "finished"
        return "ready" if self._t_prev == -math.inf else "running"

    @property
    def runs_native(self) -> bool:
        """Whether steps run the compiled step (else numpy)."""
        return isinstance(self._core, CompiledStep)

    @property
    def n_steps(self) -> int:
        """L of eq. 14: the steps of one execution at the control period."""
        return self.reference.n_steps

    @property
    def w_nm(self) -> FloatArray:
        """The TP's weights now, Shape (M, N) [N m] (a copy)."""
        return self._W.copy()

    @property
    def P(self) -> FloatArray:
        """Eq. 11's covariance per basis now, Shape (N,) (shared by the joints)."""
        return np.asarray(1.0 / self._Q)

    def torque_primitive(self) -> TorquePrimitive:
        """The TP with the weights now (eq. 8), for the DMP's duration."""
        return TorquePrimitive(w=self.w_nm, tau_s=self.reference.tau_s, alpha_s=self.alpha_s)

    # -- one control step ----------------------------------------------------------------

    def step(
        self,
        t_s: float,
        p_m: ArrayLike,
        p_dot_m_s: ArrayLike,
        J: ArrayLike,
        q_rad: ArrayLike,
        q_dot_rad_s: ArrayLike,
    ) -> FloatArray:
        """tau_u of eq. 7 with tau_f(s(t)), clipped to the motors, Shape (M,) [N m]; learning,
        eq. 10-13 update the weights after it (the next step's tau_f).

        ``t_s`` [s] since the execution started, increasing; ``p_m`` Shape (3,) [m] and
        ``p_dot_m_s`` Shape (3,) [m/s] the end effector in the DMP's frame; ``J`` Shape (3, M)
        [m/rad] its position Jacobian in that frame; ``q_rad``, ``q_dot_rad_s`` Shape (M,).
        Raises NonFiniteInputError naming a NaN or Inf argument, WatchdogError when ||e||
        passes ``max_error_m`` (and at every step after it, until ``new_execution``).
        Nothing changes when it raises.
        """
        if self._trip is not None:
            raise self._trip
        t = float(t_s)
        if not (self._t_prev < t < math.inf and t >= 0.0):  # also refuses NaN
            name_time(t_s, self._t_prev)
        M = self._W.shape[0]
        p = np.asarray(p_m, dtype=np.float64)
        v = np.asarray(p_dot_m_s, dtype=np.float64)
        Jm = np.asarray(J, dtype=np.float64)
        q = np.asarray(q_rad, dtype=np.float64)
        qd = np.asarray(q_dot_rad_s, dtype=np.float64)
        if (
            p.shape != (3,)
            or v.shape != (3,)
            or Jm.shape != (3, M)
            or q.shape != (M,)
            or (qd.shape != (M,))
        ):
            name_shape(M, p, v, Jm, q, qd)
        ref = self.reference
        k, f = ref.locate(t)
        within = k < ref.n_steps and (f == 0.0 or k + 1 < ref.n_steps)
        try:
            error, tau = self._core.step(
                t,
                k,
                f,
                within,
                (t_s, p, v, Jm, q, qd),
                learn=self.learn,
                spring_ready=self._q_rest is not None,
                max_error_m=self.max_error_m,
            )
        except WatchdogError as trip:  # the step learned nothing; also while holding
            self._trip = trip
            raise
        # commit: nothing above changed the state before this point except the weights
        self._commit(t, q, within, error)
        return tau

    def _commit(self, t: float, q: FloatArray, within: bool, error: float) -> None:
        """The state after a step at ``t`` with ||e|| = ``error`` [m] (not p_dot's)."""
        self._t_prev = t
        kq = self.gains.kq_nm_per_rad
        if self._q_rest is None and kq != 0.0:  # the engine's q_0
            self._q_rest = q.copy()
            self._posture[2] = kq * self._q_rest
        if within:
            self.steps += 1
            self.e_p_m += error
            if error > self.max_seen_error_m:
                self.max_seen_error_m = error
        else:
            self._finished = True
