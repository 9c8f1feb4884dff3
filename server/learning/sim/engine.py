"""The per-step engine: eq. 7 and eq. 10-13 at every control step, for a batch of movements.

Per step k and simulation b: read q, q_dot, p and J at the state of step k, compute the
TP's torque tau_f(s_k) from the current weights (eq. 8), the eq. 7 command (clipped to the
motors), and apply it for one MuJoCo step; then eps(k) (eq. 13) updates the weights
(eq. 10) with the covariance of eq. 11. The weights therefore change within an execution,
as in the paper. All B simulations share one numpy call per term and step, and MuJoCo steps
them on a thread pool (``mujoco.batch.Batch``).

Two backends run the same loop: ``batch`` (mujoco.batch, the default) and ``reference``
(one MjData per simulation, mj_step / mj_kinematics / mj_jacSite), so a test can check the
batched path against plain MuJoCo. The engine names of the API pick them: ``exact`` is
``batch`` and ``reference`` is ``reference`` (``params.ENGINES``; ``sim/factory.py`` builds
an engine from its name).

Where the compiled core builds (server/learning/native; CMPDB_NATIVE=0 turns it off), the
``batch`` backend runs the whole loop in C++ instead (sim/native_loop.py): the same
arithmetic, no Python per step; the numpy loop stays its fallback and reference
(tests/learning/test_native_core.py checks them against each other). A step log always
takes the numpy loop: it records from Python at every step.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence

import numpy as np
from mujoco.batch import Batch

from server.learning import native as native_core
from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.rls import RecursiveRegression
from server.learning.sim.native_loop import GroupArrays, NativeLoop, supports
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.sim.step_log import RecordingStepper, StepLog
from server.learning.sim.steppers import BatchStepper, LoopStepper, Stepper
from server.learning.tp import TorquePrimitive

BACKENDS = ("batch", "reference")


def _own(array: np.ndarray) -> np.ndarray:
    """``array`` as C-contiguous float64: no copy for a plan's own arrays (the core's need)."""
    return np.ascontiguousarray(array, dtype=np.float64)


class PerStepEngine:
    """Runs B executions per call, step by step, on either backend (the ``exact`` and the
    ``reference`` engine). A context manager (owns MuJoCo batches).

    ``plant``: the robot model and its eq. 7 law; ``learning``: alpha_t, beta_t of eq. 13.
    Plans of different lengths L are run as separate batches.

    ``learn_in_contact`` False (opt-in, a deviation from the paper): eq. 10 stops at the
    first step of an execution that ends with the robot touching the scene, for the rest of
    that execution: from the contact on the scene, not the TP, moves the arm, and eq. 13
    there teaches the TP to push into it (docs/decisions/learn-in-contact.md). Without contact
    it is the paper's method, step for step.

    ``anti_windup`` True (the default; a deviation that acts only when a motor saturates): a
    joint whose command is beyond its motor's limit learns none of the push the motor cannot
    give, and no weight of a learning movement grows past its joint's limit, so eq. 10 cannot
    integrate torque that will never be applied (docs/decisions/anti-windup.md). Without
    saturation it is the paper's method, bit for bit; False: eq. 10 as written, always.

    ``gain_floor`` True (opt-in, a deviation; it acts once eq. 11 has averaged over past
    executions): eq. 10's gains of each basis summed over an execution are lifted
    to at least K_p / alpha_t (``rls.execution_gain_scale``), so that one execution still
    moves the TP by the impedance's own torque at the error
    (docs/decisions/execution-gain-floor.md). False (the default): eq. 10-11 as written.

    ``step_log``: record every step's observation and command there (``sim/step_log.py``;
    off by default, and the loop's code is the same either way).

    ``native``: the ``batch`` backend's loop in the compiled core (None: where it builds and
    CMPDB_NATIVE is not 0; False: always numpy; True: the core, whatever CMPDB_NATIVE says,
    or InvalidInputError).
    """

    def __init__(
        self,
        plant: ImpedancePlant,
        learning: LearningGains,
        *,
        nthread: int = 1,
        backend: str = "batch",
        learn_in_contact: bool = True,
        anti_windup: bool = True,
        gain_floor: bool = False,
        step_log: StepLog | None = None,
        native: bool | None = None,
    ) -> None:
        if backend not in BACKENDS:
            raise InvalidInputError("backend", f"must be one of {BACKENDS}, got {backend!r}")
        rot = plant.robot.base_pose[1]
        if not np.allclose(rot, np.eye(3)) or not np.allclose(plant.robot.base_pose[0], 0.0):
            raise InvalidInputError("robot", "the engine needs the base frame at the world origin")
        model = plant.model
        limited = model.actuator_ctrllimited.astype(bool)
        ranges = model.actuator_ctrlrange
        if not (
            limited.all()
            and np.allclose(ranges[:, 1], plant.law.tau_max_nm)
            and np.allclose(ranges[:, 0], -plant.law.tau_max_nm)
        ):
            raise InvalidInputError("robot", "every motor needs ctrlrange = +-its torque limit")
        self.plant = plant
        self.learning = learning
        self.nthread = max(1, int(nthread))
        self.backend = backend
        self.learn_in_contact = bool(learn_in_contact)
        self.anti_windup = bool(anti_windup)
        self.gain_floor = bool(gain_floor)
        self.step_log = step_log
        self._steppers: dict[int, Stepper] = {}
        self._native_loops: dict[int, NativeLoop] = {}
        # why: no Python between steps, numpy kept as reference (docs/decisions/native-loop.md)
        self._native: ctypes.CDLL | None = None
        if native is not False:
            can = backend == "batch" and step_log is None and supports(plant)
            self._native = native_core.core(respect_switch=native is None) if can else None
            if native and self._native is None:
                raise InvalidInputError(
                    "native", "the compiled loop is unavailable here (backend, step log, build)"
                )

    def close(self) -> None:
        self._steppers.clear()
        self._native_loops.clear()

    @property
    def min_execution_gain(self) -> float:
        """The floor of one execution's eq. 10 gain per basis: K_p / alpha_t (0: none)."""
        alpha = self.learning.alpha_t
        if not self.gain_floor or alpha <= 0.0:
            return 0.0
        return float(self.plant.law.gains.kp_n_per_m / alpha)

    @property
    def runs_native(self) -> bool:
        """True where the loop runs in the compiled core."""
        return self._native is not None

    def __enter__(self) -> PerStepEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def execute(
        self, plans: Sequence[ExecutionPlan], tps: Sequence[TorquePrimitive]
    ) -> list[ExecutionRecord]:
        """Execute each plan once with its TP fixed (no learning)."""
        if len(plans) != len(tps):
            raise InvalidInputError("tps", "needs one TP per plan")
        regressions = [RecursiveRegression(tp.w) for tp in tps]
        return self.run(plans, regressions, [False] * len(plans))

    def run(
        self,
        plans: Sequence[ExecutionPlan],
        regressions: Sequence[RecursiveRegression],
        learn: Sequence[bool],
    ) -> list[ExecutionRecord]:
        """Execute each plan from rest at its start posture (``plan.q0_rad``, default home);
        where ``learn``, eq. 10-11 update its regression's weights (and covariances) at every
        step. Plans of different start postures share a batch. Returns one record per plan."""
        if not (len(plans) == len(regressions) == len(learn)) or not plans:
            raise InvalidInputError("plans", "needs one regression and flag per plan, >= 1 plan")
        M = self.plant.n_joints
        for plan, regression in zip(plans, regressions, strict=True):
            if regression.w.shape != (M, plan.n_basis):
                raise InvalidInputError(
                    "tp.w", f"expected shape {(M, plan.n_basis)}, got {regression.w.shape}"
                )
            if not np.isclose(plan.dt_s, self.plant.timestep_s):
                raise InvalidInputError("plan.dt_s", "plans run at the model's timestep")
            if plan.q0_rad is not None and plan.q0_rad.shape != (self.plant.model.nq,):
                raise InvalidInputError(
                    "plan.q0_rad",
                    f"expected shape ({self.plant.model.nq},), got {plan.q0_rad.shape}",
                )
        groups: dict[int, list[int]] = {}
        for i, plan in enumerate(plans):
            groups.setdefault(plan.n_steps, []).append(i)
        records: list[ExecutionRecord | None] = [None] * len(plans)
        for members in groups.values():
            out = self._run_group(
                [plans[i] for i in members],
                [regressions[i] for i in members],
                np.array([bool(learn[i]) for i in members]),
            )
            for i, record in zip(members, out, strict=True):
                records[i] = record
        return [r for r in records if r is not None]

    def _stepper(self, nsim: int) -> Stepper:
        if nsim not in self._steppers:
            stepper: Stepper
            if self.backend == "batch":
                batch = Batch(self.plant.model, nsim, self.nthread, persistent=True)
                stepper = BatchStepper(self.plant, batch)
            else:
                stepper = LoopStepper(self.plant, nsim)
            if self.step_log is not None:
                stepper = RecordingStepper(stepper, self.step_log)
            self._steppers[nsim] = stepper
        return self._steppers[nsim]

    def _native_loop(self, nsim: int) -> NativeLoop:
        if nsim not in self._native_loops:
            assert self._native is not None
            self._native_loops[nsim] = NativeLoop(self._native, self.plant, nsim)
        return self._native_loops[nsim]

    def _numpy_loop(self, a: GroupArrays, signal: LearningGains | None) -> np.ndarray:
        """The per-step loop in numpy (the fallback and reference of the compiled core):
        fills ``a``'s records and updates ``a.W`` in place; returns the failed simulations."""
        law, dt = self.plant.law, self.plant.timestep_s
        B, L = len(a.p_d_m), a.p_d_m[0].shape[0]
        p_d = np.stack(a.p_d_m, axis=1)  # (L, B, 3)
        p_dot_d = np.stack(a.p_dot_d_m_s, axis=1)
        p_ddot_d = np.stack(a.p_ddot_d_m_s2, axis=1)
        psi_n = np.stack(a.psi_n, axis=1)[..., None]  # (L, B, N, 1)
        step_gain = np.stack(a.step_gain, axis=1)[:, :, None, :]  # (L, B, 1, N)
        W = a.W
        limit = a.tau_max_nm
        limit_w = a.limit_w_nm[:, :, None]  # (B, M, 1)
        q0 = a.q0_rad
        # The records are stored (B, L, ...); written here through (L, B, ...) views.
        p_rec, q_rec = a.p_rec_m.transpose(1, 0, 2), a.q_rec_rad.transpose(1, 0, 2)
        tau_rec, force_rec = a.tau_rec_nm.transpose(1, 0, 2), a.force_rec_n.T
        ki = law.gains.ki != 0.0
        touches = self.plant.contacts.any
        stepper = self._stepper(B)
        stepper.reset(q0)
        p_dot_prev = np.zeros((B, 3))
        free = np.ones(B, dtype=bool)  # no contact yet in this execution (learn_in_contact)
        failed = np.zeros(B, dtype=bool)
        with np.errstate(all="ignore"):  # a diverging simulation is reported, not raised
            for k in range(L):
                q, q_dot, p, J = stepper.observe()
                p_dot = np.matmul(J, q_dot[:, :, None])[:, :, 0]
                e = p_d[k] - p
                e_dot = p_dot_d[k] - p_dot
                tau_f = np.matmul(W, psi_n[k])[:, :, 0]  # eq. 8 with w(k)
                e_ddot = None
                if ki:  # the acceleration of step k is not known before its torque
                    e_ddot = p_ddot_d[k] - (p_dot - p_dot_prev) / dt
                    p_dot_prev = p_dot
                # The motors clamp ctrl to +-tau_max in MuJoCo (checked in __init__): the
                # recorded command is saturated once after the loop, the same numbers.
                tau, eps = law.command(J, e, e_dot, q, q_dot, tau_f, e_ddot, signal, q_rest_rad=q0)
                p_rec[k], q_rec[k], tau_rec[k] = p, q, tau
                stepper.apply(tau)
                # MuJoCo resets a simulation that went bad and counts a warning, but a later
                # reset can zero the count (MuJoCo 4.1): each step's failure is kept.
                failed |= stepper.failed()
                if touches:
                    force_rec[k] = stepper.contact_force_n()
                    if eps is not None and not self.learn_in_contact:  # the opt-in
                        free &= force_rec[k] == 0.0
                        eps = eps * free[:, None]
                if eps is not None:  # eq. 10: w(k+1) = w(k) + psi P(k+1) eps(k)
                    if self.anti_windup:  # none of the push a saturated motor cannot give
                        windup = (np.abs(tau) > limit) & (eps * tau > 0.0)
                        if windup.any():
                            eps = np.where(windup, 0.0, eps)
                    W += eps[:, :, None] * step_gain[k]
                    if self.anti_windup:  # no weight past its motor's limit
                        np.clip(W, -limit_w, limit_w, out=W)
        return failed

    def _run_group(
        self,
        plans: list[ExecutionPlan],
        regressions: list[RecursiveRegression],
        learn: np.ndarray,
    ) -> list[ExecutionRecord]:
        B, L = len(plans), plans[0].n_steps
        model, law, gains = self.plant.model, self.plant.law, self.learning
        M, N = self.plant.n_joints, plans[0].n_basis
        if any(plan.n_basis != N for plan in plans):
            raise InvalidInputError("plans", "a batch shares one number of TP bases")
        # Everything that does not depend on the state is laid out before the loop.
        # Eq. 11 does not see the error: its covariance path, hence psi_i P_i(t+1) of eq. 10,
        # is known for the whole execution (rls.py). Zero where a movement does not learn.
        no_gain = np.zeros((L, N))
        floor = self.min_execution_gain
        step_gain = [
            _own(r.shared_iteration_gains(plan.schedule(r.lam), min_execution_gain=floor))
            if learning
            else no_gain
            for plan, r, learning in zip(plans, regressions, learn, strict=True)
        ]
        W = np.stack([regression.w for regression in regressions])  # (B, M, N), in place
        signal = gains if learn.any() else None
        p_rec = np.empty((B, L, 3))  # one simulation's record contiguous (the core's threads)
        q_rec = np.empty((B, L, model.nq))
        tau_rec = np.empty((B, L, M))
        force_rec = np.zeros((B, L))
        home = self.plant.robot.home_qpos
        q0 = np.stack([home if plan.q0_rad is None else plan.q0_rad for plan in plans])
        limit = law.tau_max_nm  # (M,) [N m]
        # (B, M, 1): a learning movement's weights of joint j stay within its limit; a fixed
        # TP (a check, batched with learning movements) is never touched.
        limit_w = np.where(learn[:, None, None], limit[None, :, None], np.inf)
        arrays = GroupArrays(
            p_d_m=[_own(plan.p_d_m) for plan in plans],
            p_dot_d_m_s=[_own(plan.p_dot_d_m_s) for plan in plans],
            p_ddot_d_m_s2=[_own(plan.p_ddot_d_m_s2) for plan in plans],
            psi_n=[_own(plan.psi_normalized) for plan in plans],
            step_gain=step_gain,
            q0_rad=np.ascontiguousarray(q0, dtype=np.float64),
            tau_max_nm=np.ascontiguousarray(limit, dtype=np.float64),
            limit_w_nm=np.ascontiguousarray(limit_w.reshape(B, M)),
            W=W,
            p_rec_m=p_rec,
            q_rec_rad=q_rec,
            tau_rec_nm=tau_rec,
            force_rec_n=force_rec,
        )
        if self._native is not None:
            failed = self._native_loop(B).run(
                arrays,
                signal,
                nthread=self.nthread,
                anti_windup=self.anti_windup,
                learn_in_contact=self.learn_in_contact,
            )
        else:
            failed = self._numpy_loop(arrays, signal)
            tau_rec = law.saturate(tau_rec)  # the core records it saturated
        for b in np.flatnonzero(learn):
            regressions[b].w = W[b].copy()
        return [
            ExecutionRecord(
                times_s=plan.times_s,
                p_d_m=plan.p_d_m,
                p_m=p_rec[b] if not failed[b] else np.full((L, 3), np.nan),
                qpos=q_rec[b],
                tau_total_nm=tau_rec[b],
                w_end=W[b].copy(),
                contact_force_n=force_rec[b].copy(),
            )
            for b, plan in enumerate(plans)
        ]
