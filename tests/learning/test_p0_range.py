"""The range of P_0 for which eq. 11 stays finite (rls.P0_RANGE), and the bounds the core
puts on a learning run's options: P_0 in LearningParams, LearningConfig and the RLS itself,
e_c / L at most 10 cm per step (issue 22)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from server.learning import InvalidInputError, IterationSchedule, RbfBasis, RecursiveRegression
from server.learning.learner import MAX_MEAN_ERROR_M, LearningConfig
from server.learning.params import LearningParams
from server.learning.phase import TorquePhase
from server.learning.rls import P0_RANGE
from server.learning.tp import ALPHA_S

#: The longest movement a job runs (60 s) at the robots' 1 ms step, on the TP's 30 bases.
DURATION_S, DT_S = 60.0, 1e-3
#: Forgetting factors across (0, 1]: lambda^m underflows to 0 within 60 s below 0.988.
LAMBDAS = (0.5, 0.9, 0.999, 1.0)
#: The edges measured by bisection over the floats (the comment of rls.P0_RANGE).
FIRST_FINITE, LAST_FINITE = 5.56268464626801e-309, 1.7976931348623151e308


@pytest.fixture(scope="module")
def schedules() -> dict[float, IterationSchedule]:
    t_s = DT_S * np.arange(round(DURATION_S / DT_S))
    psi = RbfBasis(30, ALPHA_S).psi(TorquePhase(ALPHA_S).s_of_time(t_s, DURATION_S))
    return {lam: IterationSchedule(psi, lam) for lam in LAMBDAS}


def _stays_finite(p0: float, schedules: dict[float, IterationSchedule]) -> bool:
    """Eq. 10's gains and P through three executions: finite, and P > 0, at every lambda."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # 1/0 and 0 x inf are the point
        for lam, schedule in schedules.items():
            rls = RecursiveRegression(np.zeros((2, 30)), lam=lam)
            rls.P[...] = p0  # past the constructor's own check: what eq. 11 does with it
            for _ in range(3):
                gains = rls.shared_iteration_gains(schedule)
                if not (
                    np.isfinite(gains).all() and np.isfinite(rls.P).all() and (rls.P > 0).all()
                ):
                    return False
    return True


def test_eq_11_stays_finite_over_the_range_and_breaks_just_outside(schedules) -> None:
    for p0 in (*P0_RANGE, 1.0, 1e-300, 1e300):
        assert _stays_finite(p0, schedules), p0
    # The exact edges lie just outside the range the core allows, and the floats beyond them
    # break: Q_0 = 1/P_0 = inf below, a subnormal Q_0 whose reciprocal is inf above.
    assert P0_RANGE[0] > FIRST_FINITE and P0_RANGE[1] < LAST_FINITE
    assert _stays_finite(FIRST_FINITE, schedules)
    assert not _stays_finite(float(np.nextafter(FIRST_FINITE, 0.0)), schedules)
    assert _stays_finite(LAST_FINITE, schedules)
    assert not _stays_finite(float(np.nextafter(LAST_FINITE, np.inf)), schedules)


@pytest.mark.parametrize("p0", [P0_RANGE[0] / 2, 5e-324, 2 * P0_RANGE[1], np.nan, np.inf, -1.0])
def test_the_core_refuses_p0_outside_the_range(p0: float) -> None:
    with pytest.raises(InvalidInputError) as info:
        LearningParams(engine="exact", alpha_t=1.0, beta_t=0.5, p0=p0)
    assert info.value.field == "p0"
    assert info.value.message.startswith("the initial covariance P_0 must lie in [2.23e-308")
    with pytest.raises(InvalidInputError):
        LearningConfig(p0=p0)
    with pytest.raises(InvalidInputError) as info:
        RecursiveRegression(np.zeros((2, 3)), P0=p0)
    assert info.value.field == "P0"
    for inside in P0_RANGE:
        LearningParams(engine="exact", alpha_t=1.0, beta_t=0.5, p0=inside)
        LearningConfig(p0=inside)


def test_a_mean_error_above_10_cm_per_step_is_refused() -> None:
    LearningConfig(mean_error_m=MAX_MEAN_ERROR_M)
    with pytest.raises(InvalidInputError) as info:
        LearningConfig(mean_error_m=0.1001)
    assert info.value.field == "mean_error_m"
    assert "above 0.1 m is no tracking" in info.value.message
    with pytest.raises(InvalidInputError, match="must be a finite number > 0"):
        LearningConfig(mean_error_m=0.0)
