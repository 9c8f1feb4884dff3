"""Autonomous TP learning (eq. 10-14): execute, update, repeat until e_p < e_c.

``learn`` takes plans (one per movement; several are learned side by side, in one batch of
the engine), an engine, initial TPs and an optional iteration callback, and returns a frozen
trace. It never writes to a database, the network or the screen.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike

from server.learning.check_rule import should_check
from server.learning.error_metric import e_c_m
from server.learning.errors import InvalidInputError
from server.learning.rls import DEFAULT_LAMBDA, RecursiveRegression, check_p0
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.record import ExecutionRecord
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray, positive

#: An execution whose e_p is this many times the best of its run has blown up: learning has
#: become unstable (the weights cannot run away: the engine keeps them within the motors'
#: limits; docs/decisions/divergence.md).
BLOWUP_FACTOR = 10.0
#: The largest e_c / L a run may stop at [m]: a mean tracking error of 10 cm per step is no
#: tracking at all (the arms reach 0.4 m and 1.3 m), so a larger threshold is a mistake in
#: e_c (a total given for a mean, or millimetres for metres), not a goal.
MAX_MEAN_ERROR_M = 0.1


@dataclass(frozen=True)
class LearningConfig:
    """Stopping rule and RLS parameters of one learning run.

    ``mean_error_m``: e_c of eq. 14 as a mean per step, e_c = L * mean_error_m [m].
    ``max_iterations``: the most executions, the check of a converged TP included.
    ``lam``, ``p0``: lambda and the initial covariance P_0 of eq. 11 (paper: 0.995 and 1;
    the default lambda is 0.999 per 1 ms step: docs/decisions/lambda-per-step.md).
    """

    mean_error_m: float = 1e-3
    max_iterations: int = 15
    lam: float = DEFAULT_LAMBDA
    p0: float = 1.0
    #: Stop as diverged when e_p grew this many iterations in a row.
    growth_patience: int = 3
    #: A learning execution with e_p below this many times e_c may have its end-of-execution
    #: TP executed once with the weights fixed, and that check decides; once a check has been
    #: measured, its ratio says how far above e_c (``check_rule``). The paper stops when a
    #: learning execution meets e_c (1.0 here); the TP it stores is then checked too.
    # why: a fixed TP usually tracks better than while it learned, so 1.5 stops one execution
    # sooner (docs/decisions/convergence-check.md)
    check_below: float = 1.5

    def __post_init__(self) -> None:
        mean_m = positive("mean_error_m", self.mean_error_m)
        if mean_m > MAX_MEAN_ERROR_M:
            raise InvalidInputError(
                "mean_error_m",
                f"a mean error per step above {MAX_MEAN_ERROR_M:g} m is no tracking; got "
                f"{mean_m:g} m",
            )
        check_p0("p0", self.p0)
        if self.check_below < 1.0:
            raise InvalidInputError("check_below", "must be >= 1 (a check must be able to pass)")
        if not 0.0 < self.lam <= 1.0:
            raise InvalidInputError("lambda", f"must lie in (0, 1], got {self.lam}")
        for name in ("max_iterations", "growth_patience"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise InvalidInputError(name, f"must be an integer >= 1, got {value!r}")

    def e_c(self, plan: ExecutionPlan) -> float:
        """e_c of eq. 14 for ``plan``'s L steps [m]."""
        return e_c_m(self.mean_error_m, plan.n_steps)


@dataclass(frozen=True)
class IterationLog:
    """One execution: its metrics, the TP it started with, and the path (decimated)."""

    index: int
    e_p: float
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: FloatArray
    #: The TP at the start of the execution (eq. 10 changes it during a learning execution).
    tp: TorquePrimitive
    #: The execution decimated to at most 200 samples: times [s] Shape (n,), actual
    #: end-effector path [m] Shape (n, 3) (base frame), joint positions Shape (n, nq).
    times_s: FloatArray
    path_m: FloatArray
    qpos: FloatArray
    met: bool
    #: Whether eq. 10-11 ran during this execution; False for a check of a fixed TP.
    learned: bool = True
    #: The TP the next execution starts from; None when learning stopped here.
    tp_next: TorquePrimitive | None = None
    #: Scenes with contact: the largest net contact force of the execution [N] (every
    #: step) and, per decimated sample, the largest force from it to the next, Shape (n,).
    peak_contact_force_n: float = 0.0
    contact_force_n: FloatArray = field(default_factory=lambda: np.zeros(0))

    @property
    def converged(self) -> bool:
        """Whether this is the execution learning ends on: e_p < e_c with the TP fixed."""
        return self.met and not self.learned

    def is_finite(self) -> bool:
        """Whether every metric and sampled array is finite (False after a divergence)."""
        scalars = (self.e_p, self.mean_error_m, self.max_error_m, self.final_error_m)
        arrays = (self.peak_torque_nm, self.path_m, self.qpos)
        return bool(np.all(np.isfinite(scalars)) and all(np.all(np.isfinite(a)) for a in arrays))


@dataclass(frozen=True)
class LearningResult:
    """``tp``: on convergence, the TP whose fixed-weight execution (``final``) met e_c."""

    tp: TorquePrimitive
    converged: bool
    stop_reason: str
    e_c: float
    trace: tuple[IterationLog, ...] = field(repr=False)

    @property
    def iterations(self) -> int:
        """Learning executions (the paper's I): those during which eq. 10-11 ran."""
        return sum(1 for log in self.trace if log.learned)

    @property
    def executions(self) -> int:
        """Every execution, the fixed-TP checks included."""
        return len(self.trace)

    @property
    def final(self) -> IterationLog:
        return self.trace[-1]


def _log(
    iteration: int, record: ExecutionRecord, tp: TorquePrimitive, e_c: float, learned: bool
) -> IterationLog:
    index = record.decimation()
    return IterationLog(
        index=iteration,
        e_p=record.e_p,
        mean_error_m=record.mean_error_m,
        max_error_m=record.max_error_m,
        final_error_m=record.final_error_m,
        peak_torque_nm=record.peak_torque_nm,
        tp=tp,
        times_s=record.times_s[index],
        path_m=record.p_m[index],
        qpos=record.qpos[index],
        met=bool(record.e_p < e_c),
        learned=learned,
        peak_contact_force_n=float(np.max(record.contact_force_n, initial=0.0)),
        # the largest force of each decimation window: a 1 ms impact is never dropped
        contact_force_n=np.maximum.reduceat(record.contact_force_n, index.astype(np.intp)),
    )


def _divergence(record: ExecutionRecord, history: list[float], patience: int) -> str | None:
    if not record.is_finite():
        return "diverged: the simulation became unstable (non-finite or reset by MuJoCo)"
    if history[-1] > BLOWUP_FACTOR * min(history):
        return (
            f"diverged: e_p {history[-1]:.3g} m is over {BLOWUP_FACTOR:g}x its best "
            f"({min(history):.3g} m)"
        )
    # Growth from a plateau's noise is not divergence: it must also have doubled the best.
    if (
        len(history) > patience
        and all(b > a for a, b in zip(history[-patience - 1 :], history[-patience:], strict=False))
        and history[-1] > 2.0 * min(history)
    ):
        return f"diverged: e_p grew for {patience} iterations in a row, past twice its best"
    return None


def _out_of_executions(n: int, last: IterationLog, learned: bool, e_c: float) -> str:
    """Why learning stopped at ``max_iterations``, as the last execution shows it."""
    if learned and last.e_p < e_c:
        # e_p met e_c while the weights changed: only a fixed-TP execution can say if the TP
        # does, and none was left (the result is the TP that ran, whose e_p is known)
        return (
            f"stopped after {n} executions: the last met e_c while learning (e_p "
            f"{last.e_p:.3g} < {e_c:.3g}), with none left to check its TP with the weights fixed"
        )
    return f"stopped: e_p >= e_c after {n} executions"


def learn(
    engine: PerStepEngine,
    plans: Sequence[ExecutionPlan],
    initial_tps: Sequence[TorquePrimitive] | None = None,
    config: LearningConfig | None = None,
    *,
    check_first: bool = False,
    initial_p0: Sequence[ArrayLike] | None = None,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
) -> list[LearningResult]:
    """Learn one TP per plan; ``iter_callback(plan_index, iteration, log)`` after each run.

    Every execution learns (eq. 10-13 per step) until one's fixed TP is predicted to meet
    e_c (``check_rule.should_check``: within ``config.check_below`` x e_c, nearer e_c after a
    check of the movement failed). The weights changed during that execution, so its
    end-of-execution TP is then executed once more with fixed weights: if that check meets
    e_c, it is the result (the TP that met e_c), else learning goes on from it.
    ``check_first``: the first execution is such a check of the initial TP (a generalized
    estimate is stored at once when it meets e_c). ``initial_p0``: P_0 of eq. 11 per plan,
    a float or Shape (N,) per basis (a generalized start's, ``warm_start.warm_start_p0``);
    None: ``config.p0`` for all. All plans run side by side on the engine. The callback
    sees every execution once.
    """
    config = config or LearningConfig()
    M = engine.plant.n_joints
    tps = list(initial_tps) if initial_tps is not None else [p.zero_tp(M) for p in plans]
    if len(tps) != len(plans):
        raise InvalidInputError("initial_tps", "needs one TP per plan")
    for plan, tp in zip(plans, tps, strict=True):
        plan.check_tp(tp)
    p0s = list(initial_p0) if initial_p0 is not None else [config.p0] * len(plans)
    if len(p0s) != len(plans):
        raise InvalidInputError("initial_p0", "needs one P_0 per plan")
    regressions = [
        RecursiveRegression(tp.w, P0=p0, lam=config.lam) for tp, p0 in zip(tps, p0s, strict=True)
    ]
    traces: list[list[IterationLog]] = [[] for _ in plans]
    results: list[LearningResult | None] = [None] * len(plans)
    checking = [check_first] * len(plans)
    e_cs = [config.e_c(plan) for plan in plans]

    def stop(i: int, tp: TorquePrimitive, converged: bool, reason: str) -> None:
        results[i] = LearningResult(tp, converged, reason, e_cs[i], tuple(traces[i]))

    for iteration in range(config.max_iterations):
        active = [i for i, result in enumerate(results) if result is None]
        if not active:
            break
        learning = [not checking[i] for i in active]
        records = engine.run([plans[i] for i in active], [regressions[i] for i in active], learning)
        for i, record, learned in zip(active, records, learning, strict=True):
            before = tps[i]
            log = _log(iteration, record, before, e_cs[i], learned)
            traces[i].append(log)
            reason = _divergence(record, [t.e_p for t in traces[i]], config.growth_patience)
            if log.met and not learned:
                stop(i, before, True, "converged: e_p < e_c with the TP fixed")
            elif reason is not None:
                stop(i, before, False, reason)
            elif iteration + 1 == config.max_iterations:
                stop(i, before, False, _out_of_executions(iteration + 1, log, learned, e_cs[i]))
            else:
                tps[i] = before.with_weights(record.w_end)
                # A learning execution (nearly) met e_c: check its end TP with weights fixed.
                checking[i] = should_check(
                    [t.e_p for t in traces[i]],
                    [t.learned for t in traces[i]],
                    e_cs[i],
                    config.check_below,
                )
            if results[i] is None:
                log = replace(log, tp_next=tps[i])
                traces[i][-1] = log
            if iter_callback is not None:
                iter_callback(i, iteration, log)
    return [r for r in results if r is not None]
