"""When a learning execution's end TP is checked with the weights fixed (eq. 14's stop).

The fixed TP's e_p is predicted as rho x the learning execution's e_p, and the TP is checked
when that prediction meets e_c. rho is ``1 / check_below`` until a check has been measured,
then the last measured check's ratio (its fixed e_p over the e_p of the learning execution
just before it), per movement: the ratio varies across movements (0.50-0.95 over the
learning matrix's checks) more than along one movement's. It is kept within
``[1 / check_below, 1]``: never checked from above ``check_below`` x e_c, and always from
below e_c, so ``check_below = 1.0`` is the paper's rule (docs/decisions/convergence-check.md).

A check that no learning execution triggered (``check_first``: a generalized estimate, a
resumed job's first execution) has no learning e_p to divide by: it gives no ratio.
"""

from __future__ import annotations

from collections.abc import Sequence


def check_ratio(e_p_m: Sequence[float], learned: Sequence[bool], check_below: float) -> float:
    """rho: the predicted fixed e_p over a learning execution's e_p, from the executions so
    far (their e_p [m] and whether each learned, in order)."""
    prior = 1.0 / check_below
    for k in range(len(e_p_m) - 1, 0, -1):
        if not learned[k] and learned[k - 1] and e_p_m[k - 1] > 0.0:
            return min(1.0, max(prior, e_p_m[k] / e_p_m[k - 1]))
    return prior


def should_check(
    e_p_m: Sequence[float], learned: Sequence[bool], e_c_m: float, check_below: float
) -> bool:
    """Whether the next execution checks the last one's end TP with the weights fixed: the
    last learned and its predicted fixed e_p (``check_ratio`` x its e_p) is below e_c."""
    if not e_p_m or not learned[-1]:
        return False
    return check_ratio(e_p_m, learned, check_below) * e_p_m[-1] < e_c_m
