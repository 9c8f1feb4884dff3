"""match_stiff_to_error on synthetic error curves (docs/decisions/stiff-matching.md): where the
error falls with the gains it finds what a bisection over the whole range finds, and an error
that rises again near the top of the range (a 1 ms loop near its stability limit) does not
decide the match."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import numpy as np
import pytest

from server.experiments import scored
from server.learning.robots import load_robot


def _whole_range_bisection(error: Callable[[float], float], target: float) -> float:
    """The former rule: bisection on [-2, 2] in log10 f from its upper end, 14 halvings."""
    lo, hi = -2.0, 2.0
    if error(hi) > target:
        return hi
    if error(lo) <= target:
        return lo
    for _ in range(14):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if error(mid) <= target else (mid, hi)
    return lo if abs(error(lo) - target) < abs(error(hi) - target) else hi


def _match(monkeypatch: pytest.MonkeyPatch, error: Callable[[float], float], target: float):
    """match_stiff_to_error with each execution replaced by error(log10 f); the log10 f of
    its result and how many executions it ran."""
    robot = load_robot("coman_arm")
    stiff_kp = robot.gains["stiff"].kp_n_per_m
    calls: list[float] = []

    def execute_once(robot, gains, plan, tp, learning, *, scored_steps):
        log_factor = float(np.log10(gains.kp_n_per_m / stiff_kp))
        calls.append(log_factor)
        value = error(log_factor)
        return SimpleNamespace(mean_error_m=value, is_finite=lambda: bool(np.isfinite(value)))

    monkeypatch.setattr(scored, "execute_once", execute_once)
    plan = SimpleNamespace(zero_tp=lambda dof: None)
    match = scored.match_stiff_to_error
    factor, record = match(robot, plan, target, None, scored_steps=1)  # type: ignore[arg-type]
    assert record.mean_error_m == error(float(np.log10(factor)))
    return float(np.log10(factor)), len(calls)


@pytest.mark.parametrize("target_m", [3e-4, 1e-3, 2.7e-3, 8e-3])
def test_a_falling_error_is_matched_where_the_whole_range_bisection_matches(
    monkeypatch: pytest.MonkeyPatch, target_m: float
) -> None:
    def falling(log_factor: float) -> float:  # 1 cm at f = 1/100, falling with the gains
        return 1e-2 * 10.0 ** (-0.8 * (log_factor + 2.0))

    found, runs = _match(monkeypatch, falling, target_m)
    # the same grid point (to the round trip through 10^x and log10)
    assert abs(found - _whole_range_bisection(falling, target_m)) < 1e-12
    assert abs(falling(found) - target_m) < 1e-3 * target_m  # and it matches
    assert runs <= 9 + 11 + 2  # scan, the remaining halvings, the two ends


def test_an_error_that_rises_near_the_top_of_the_range_does_not_decide(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Falls to 0.2 mm at f = 10, then rises to 2.4 mm at f = 100: iiwa14's hammer on the numpy
    # loop (0.83 mm at f = 2.14, 0.27 at 10, 0.23 at 30, 2.43 at 100; 0.15 at 100 compiled).
    def unstable_top(log_factor: float) -> float:
        falling = 3.8e-3 * 10.0 ** (-1.16 * log_factor) if log_factor > -1 else 5e-2
        return falling if log_factor <= 1.0 else 2e-4 + 2.2e-3 * (log_factor - 1.0) ** 2

    target = 8.27e-4
    assert _whole_range_bisection(unstable_top, target) == 2.0  # the former rule: not matched
    found, _ = _match(monkeypatch, unstable_top, target)
    assert abs(unstable_top(found) - target) < 1e-3 * target
    assert 0.0 < found < 1.0  # f 1-10, where the error falls with the gains


def test_without_a_factor_that_meets_the_target_the_least_error_is_returned(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def floor(log_factor: float) -> float:  # never below 1 mm; least at f = 10
        return 1e-3 + 1e-4 * (log_factor - 1.0) ** 2

    found, runs = _match(monkeypatch, floor, 5e-4)
    assert abs(found - 1.0) < 1e-12 and runs == 9
