"""Autonomous TP learning (eq. 10-14): execute, update, repeat until e_p < e_c.

``learn`` takes plans (one per movement; several are learned side by side, which the batched
engine runs in parallel threads), an engine, initial TPs and an optional iteration callback,
and returns a frozen trace. It never writes to a database, the network or the screen.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.rls import LAMBDA, RecursiveRegression
from server.learning.sim.batched import BatchedEngine
from server.learning.sim.online import OnlineEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.record import ExecutionRecord
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray, positive

Engine = BatchedEngine | OnlineEngine


@dataclass(frozen=True)
class LearningConfig:
    """``mean_error_m``: e_c of eq. 14 as a mean per step, e_c = L * mean_error_m [m]."""

    mean_error_m: float = 1e-3
    max_iterations: int = 15
    lam: float = LAMBDA
    #: Initial RLS covariance P_0 of eq. 11. The paper's P_0 = 1 is in its units: here a
    #: basis collects sum(psi) ~ 20 per 1 kHz execution, so P_0 = 1 gives the first
    #: iteration an effective gain of ln(1 + sum psi) ~ 3 times that of later ones and the
    #: second execution overshoots (measured: 27 mm -> 42 mm). 0.03 ~ 1 / sum(psi) makes the
    #: first update like the others (RecursiveRegression itself defaults to the paper's 1).
    p0: float = 0.03
    #: Stop as diverged when e_p grew this many iterations in a row.
    growth_patience: int = 3

    def __post_init__(self) -> None:
        positive("mean_error_m", self.mean_error_m)
        positive("p0", self.p0)
        if self.max_iterations < 1:
            raise InvalidInputError("max_iterations", "must be >= 1")

    def e_c(self, plan: ExecutionPlan) -> float:
        return self.mean_error_m * plan.n_steps


@dataclass(frozen=True)
class IterationLog:
    """One execution: its metrics, the TP it ran with, and the path (decimated)."""

    index: int
    e_p: float
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: FloatArray
    tp: TorquePrimitive
    #: The execution decimated to at most 200 samples: times [s] Shape (n,), actual
    #: end-effector path [m] Shape (n, 3) (base frame), joint positions Shape (n, nq).
    times_s: FloatArray
    path_m: FloatArray
    qpos: FloatArray
    met: bool
    #: The TP the next iteration starts from (after this one's update); None when learning
    #: stopped here (met e_c or diverged). Filled for the iteration callback.
    tp_next: TorquePrimitive | None = None

    def is_finite(self) -> bool:
        """Whether every metric and sampled array is finite (False after a divergence)."""
        scalars = (self.e_p, self.mean_error_m, self.max_error_m, self.final_error_m)
        arrays = (self.peak_torque_nm, self.path_m, self.qpos)
        return bool(np.all(np.isfinite(scalars)) and all(np.all(np.isfinite(a)) for a in arrays))


@dataclass(frozen=True)
class LearningResult:
    """``iterations``: executions that missed e_c before the first that met it."""

    tp: TorquePrimitive
    converged: bool
    stop_reason: str
    e_c: float
    trace: tuple[IterationLog, ...] = field(repr=False)

    @property
    def iterations(self) -> int:
        return sum(1 for log in self.trace if not log.met)

    @property
    def final(self) -> IterationLog:
        return self.trace[-1]


IterationCallback = Callable[[int, IterationLog], None]


def _log(iteration: int, record: ExecutionRecord, tp: TorquePrimitive, e_c: float) -> IterationLog:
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
        met=record.e_p < e_c,
    )


def _divergence(
    record: ExecutionRecord, limit_nm: FloatArray, history: list[float], patience: int
) -> str | None:
    if not record.is_finite():
        return "diverged: the simulation produced non-finite values"
    if np.any(record.peak_torque_nm > limit_nm * 1.5):
        return "diverged: joint torque beyond 1.5x the motor limit (saturation)"
    # Growth from a plateau's noise is not divergence: it must also have doubled the best.
    if (
        len(history) > patience
        and all(b > a for a, b in zip(history[-patience - 1 :], history[-patience:], strict=False))
        and history[-1] > 2.0 * min(history)
    ):
        return f"diverged: e_p grew for {patience} iterations in a row, past twice its best"
    return None


def learn(
    engine: Engine,
    plans: Sequence[ExecutionPlan],
    initial_tps: Sequence[TorquePrimitive] | None = None,
    config: LearningConfig | None = None,
    *,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
) -> list[LearningResult]:
    """Learn one TP per plan; ``iter_callback(plan_index, iteration, log)`` after each run.

    Results whose learning stopped early keep the trace up to that iteration; the callback
    sees every execution once, after its regression update.
    """
    config = config or LearningConfig()
    M = engine.plant.n_joints
    tps = list(initial_tps) if initial_tps is not None else [p.zero_tp(M) for p in plans]
    if len(tps) != len(plans):
        raise InvalidInputError("initial_tps", "needs one TP per plan")
    regressions = [RecursiveRegression(tp.w, P0=config.p0, lam=config.lam) for tp in tps]
    limit = engine.plant.robot.torque_limit_nm
    traces: list[list[IterationLog]] = [[] for _ in plans]
    results: list[LearningResult | None] = [None] * len(plans)
    e_cs = [config.e_c(plan) for plan in plans]
    for iteration in range(config.max_iterations):
        active = [i for i, result in enumerate(results) if result is None]
        if not active:
            break
        act_plans = [plans[i] for i in active]
        before = [tps[i] for i in active]
        if isinstance(engine, OnlineEngine):
            records = engine.execute_and_learn(act_plans, [regressions[i] for i in active])
        else:
            records = engine.execute(act_plans, before)
        logs = {i: _log(iteration, records[j], before[j], e_cs[i]) for j, i in enumerate(active)}
        for j, i in enumerate(active):
            traces[i].append(logs[i])
            reason = _divergence(
                records[j], limit, [t.e_p for t in traces[i]], config.growth_patience
            )
            if logs[i].met:
                results[i] = LearningResult(
                    before[j], True, "converged: e_p < e_c", e_cs[i], tuple(traces[i])
                )
            elif reason is not None:
                results[i] = LearningResult(before[j], False, reason, e_cs[i], tuple(traces[i]))
        if isinstance(engine, BatchedEngine):
            pending = [(j, i) for j, i in enumerate(active) if results[i] is None]
            engine.learn_from(
                [plans[i] for _, i in pending],
                [regressions[i] for _, i in pending],
                [records[j] for j, _ in pending],
            )
        for i in active:
            if results[i] is None:
                w = regressions[i].w
                if not np.all(np.isfinite(w)):
                    results[i] = LearningResult(
                        tps[i], False, "diverged: non-finite TP weights", e_cs[i], tuple(traces[i])
                    )
                else:
                    tps[i] = tps[i].with_weights(w)
            # After the update, so a runner can persist the TP that learning goes on from.
            log = replace(logs[i], tp_next=tps[i] if results[i] is None else None)
            traces[i][-1] = log
            if iter_callback is not None:
                iter_callback(i, iteration, log)
    for i, result in enumerate(results):
        if result is None:
            results[i] = LearningResult(
                tps[i],
                False,
                f"stopped: e_p >= e_c after {config.max_iterations} iterations",
                e_cs[i],
                tuple(traces[i]),
            )
    return [r for r in results if r is not None]
