"""Learning from a robot's own executions (issue 24): the stopping rule of eq. 14 applied to
executions that a robot reports, and eq. 10-11 over a reported execution.

The simulated learner (``learner.learn``) runs its executions itself. On hardware the
robot runs them and posts each one's log; the service then decides, execution by
execution, with the same rule: a learning execution whose fixed TP is predicted to meet
e_c (``check_rule``) has its end TP executed once with the weights fixed, and that check
ends learning when it meets e_c; an e_p over ``BLOWUP_FACTOR`` x the best, or one that grew
``growth_patience`` executions in a row past twice the best, is a divergence.

``replay_update``: the between-executions mode (a deviation, for robots whose controller
only plays a torque table): eq. 10-11 over the samples of a whole execution after it
ended, with the error measured then, instead of at every step while it ran.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from server.learning.basis import RbfBasis
from server.learning.check_rule import should_check
from server.learning.errors import InvalidInputError
from server.learning.learner import BLOWUP_FACTOR, LearningConfig
from server.learning.learning_signal import LearningGains
from server.learning.phase import TorquePhase
from server.learning.rls import IterationSchedule, RecursiveRegression, execution_gain_scale
from server.learning.validation import FloatArray, finite_array


@dataclass(frozen=True)
class Verdict:
    """What follows a reported execution: ``outcome`` "continue" (then ``learn_next``:
    whether the next one learns, False for a fixed-TP check), "converged" (its fixed TP met
    e_c) or "failed" (``reason`` says why)."""

    outcome: Literal["continue", "converged", "failed"]
    learn_next: bool
    reason: str | None = None


def judge(
    e_p_m: Sequence[float], learned: Sequence[bool], e_c_m: float, config: LearningConfig
) -> Verdict:
    """The verdict after the executions so far: their e_p (eq. 14) [m] and whether each
    learned, in order (a resumed job's included). ``config.max_iterations`` bounds them all."""
    if not e_p_m or len(e_p_m) != len(learned):
        raise InvalidInputError("e_p_m", "needs one e_p and one learned flag per execution")
    history = [float(v) for v in e_p_m]
    last, was_learning = history[-1], bool(learned[-1])
    if not np.all(np.isfinite(history)):
        return Verdict("failed", False, "diverged: an execution reported a non-finite e_p")
    if last < e_c_m and not was_learning:
        return Verdict("converged", False, "converged: e_p < e_c with the TP fixed")
    best = min(history)
    if last > BLOWUP_FACTOR * best:
        reason = f"diverged: e_p {last:.3g} m is over {BLOWUP_FACTOR:g}x its best ({best:.3g} m)"
        return Verdict("failed", False, reason)
    patience = config.growth_patience
    tail = history[-patience - 1 :]
    if (
        len(history) > patience
        and all(b > a for a, b in itertools.pairwise(tail))
        and last > 2.0 * best
    ):
        reason = f"diverged: e_p grew for {patience} executions in a row, past twice its best"
        return Verdict("failed", False, reason)
    if len(history) >= config.max_iterations:
        return Verdict("failed", False, f"stopped: e_p >= e_c after {len(history)} executions")
    # A learning execution (nearly) met e_c: its end TP is checked with the weights fixed.
    return Verdict("continue", not should_check(history, learned, e_c_m, config.check_below))


def replay_update(
    w_nm: ArrayLike,
    P: ArrayLike,
    *,
    times_s: ArrayLike,
    eps_nm: ArrayLike,
    tau_s: float,
    alpha_s: float,
    lam: float,
    min_execution_gain: float = 0.0,
) -> tuple[FloatArray, FloatArray]:
    """Eq. 10-11 over one reported execution, sample by sample in time order.

    ``w_nm`` Shape (M, N) the weights it ran with; ``P`` Shape (N,) eq. 11's covariance
    before it; ``times_s`` Shape (n,) [s]; ``eps_nm`` Shape (n, M) eq. 13's signal at those
    times. Returns the weights and covariance after it. Samples past tau do not learn.
    ``min_execution_gain``: the engine's floor of the execution's eq. 10 gain per basis
    (``rls.execution_gain_scale``; 0: eq. 10-11 as written)."""
    w = finite_array("w_nm", w_nm, (None, None))
    M, N = w.shape
    times = finite_array("times_s", times_s, (None,))
    eps = finite_array("eps_nm", eps_nm, (times.size, M))
    regression = RecursiveRegression(w, lam=lam)
    # P of a TP learned for a while may lie below P_0's range: set, not checked as a P_0
    regression.P = np.tile(finite_array("P", P, (N,)), (M, 1))
    basis = RbfBasis(N, alpha_s)
    s = TorquePhase(alpha_s).s_of_time(times, tau_s)
    psi = basis.psi(s)
    learning = np.flatnonzero(times < tau_s)
    scale = np.ones(N)
    if min_execution_gain > 0.0:  # eq. 11's path does not see eps: its gains are known first
        path = RecursiveRegression(np.zeros((1, N)), lam=lam)
        path.P = regression.P[:1].copy()
        G = np.zeros(N)
        for k in learning:
            before = path.w.copy()
            path.update(psi[k], np.ones(1))
            G += (path.w - before)[0]
        scale = execution_gain_scale(G, min_execution_gain)
    for k in learning:
        regression.update(psi[k], eps[k], scale=scale)
    return regression.w, np.asarray(regression.P[0])


def covariance_after(P: ArrayLike, schedule: IterationSchedule) -> FloatArray:
    """Eq. 11's covariance Shape (N,) after one learning execution from ``P`` (N,): it does
    not depend on the error (rls.py), so the service knows the robot's without being told."""
    Q0 = 1.0 / finite_array("P", P, (schedule.psi.shape[1],))
    return np.asarray(1.0 / (schedule.A[-1] * Q0 + schedule.C[-1]))


def learning_signal(
    gains: LearningGains, e_m: ArrayLike, e_dot_m_s: ArrayLike, J: ArrayLike
) -> FloatArray:
    """Eq. 13 per sample: J^T (alpha_t e + beta_t e_dot). ``e_m``, ``e_dot_m_s`` Shape
    (n, 3); ``J`` Shape (n, 3, M). Returns Shape (n, M) [N m]."""
    e = finite_array("e_m", e_m, (None, 3))
    e_dot = finite_array("e_dot_m_s", e_dot_m_s, (e.shape[0], 3))
    jac = finite_array("J", J, (e.shape[0], 3, None))
    force = gains.alpha_t * e + gains.beta_t * e_dot
    return np.asarray(np.einsum("nij,ni->nj", jac, force))
