"""The RLS covariance a generalized start learns from: P_0 of eq. 11 scaled by what GPR knows.

The rule (one, for every robot and protocol; docs/decisions/warm-start.md):

    P_0,i = max(r p_0, min(p_0, P_inf,i))                      per basis i

* p_0 is the cold start's P_0 (``LearningConfig.p0``): the covariance of a TP about which
  nothing is known, the GPR prior.
* r = ``Generalization.variance_ratio`` = (sigma^2 + sigma_n^2) / (s^2 + sigma_n^2), the
  share of the prior variance of the TP weights the GPR posterior leaves at the query. A
  Gaussian prior on w with covariance p_0 and the posterior r p_0 is what an RLS that had
  started from p_0 and learned the examples would hold: r p_0 is P in eq. 11's units.
  r = 1 far from the examples (a cold start's P_0); r -> 1-2 x sigma_n^2 / (s^2 + sigma_n^2)
  at a stored query.
* P_inf,i (``stationary_p``) is the floor: the covariance eq. 11 settles at when this
  movement is executed and learned for ever (the fixed point of one execution's map). With
  a forgetting factor lambda < 1, no TP learned on this movement, however long, is more
  certain than that, so a smaller P_0 would claim a certainty learning never reaches; the
  GPR noise term alone would put P_0 near sigma_n^2 / s^2 ~ 1e-6 at a stored query, and
  such a start could not learn at all. Bounded by p_0 so the floor never raises P_0 above
  a cold start's.
"""

from __future__ import annotations

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.learner import LearningConfig
from server.learning.rls import IterationSchedule, check_p0
from server.learning.sim.plan import ExecutionPlan
from server.learning.validation import FloatArray


def stationary_p(schedule: IterationSchedule) -> FloatArray:
    """P_inf per basis, Shape (N,): P after infinitely many executions of ``schedule``.

    One execution maps Q = 1/P to A Q + C (A, C: the schedule's last row), whose fixed point
    is Q = C / (1 - A). 0 for a basis the movement never activates (C = 0: no floor, the
    basis is never learned) and for lambda = 1 (A = 1: P shrinks without bound)."""
    A, C = schedule.A[-1], schedule.C[-1]
    out = np.zeros_like(C)
    np.divide(1.0 - A, C, out=out, where=C > 0.0)
    return out


def warm_start_p0(ratio: float, config: LearningConfig, plan: ExecutionPlan) -> FloatArray:
    """P_0 per basis, Shape (N,), of a start whose GPR ``variance_ratio`` is ``ratio``.

    ``config.p0`` x ``ratio``, clamped at ``stationary_p`` of ``plan`` (module docstring);
    ratio 1 gives ``config.p0`` exactly (a cold start's covariance)."""
    r = float(ratio)
    if not 0.0 <= r <= 1.0:  # also refuses NaN
        raise InvalidInputError("variance_ratio", f"must lie in [0, 1], got {ratio!r}")
    p0 = config.p0
    floor = np.minimum(p0, stationary_p(plan.schedule(config.lam)))
    p = np.maximum(r * p0, floor)
    check_p0("P0", float(p.min()))
    return p
