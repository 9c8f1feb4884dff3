"""The ``dmp_fit`` bench suite's measurement, on tiny cases (bench/dmp_fit.py)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from bench.dmp_fit import (
    PATHS,
    classic,
    max_deviation_mm,
    measure,
    movement_primitives_fit,
    ours,
    sampled,
)


def test_the_deviation_is_the_largest_distance_inside_the_movement() -> None:
    times = np.linspace(0.0, 1.2, 13)
    clean = PATHS[0].clean
    rollout = clean(times) + np.array([0.003, 0.004, 0.0])  # 5 mm off everywhere
    rollout[5] += np.array([0.0, 0.0, 0.010])  # 11.18 mm at t = 0.5 s
    rollout[12] += np.array([1.0, 0.0, 0.0])  # after the movement's end: not counted
    assert max_deviation_mm(times, rollout, clean, 1.1) == pytest.approx(np.hypot(5, 10))


def test_the_fits_share_the_noisy_samples_and_report_the_worst_seed() -> None:
    path = PATHS[0]
    t1, y1 = sampled(path, 100.0, 0.5, 0)
    _t2, y2 = sampled(path, 100.0, 0.5, 0)
    np.testing.assert_array_equal(y1, y2)  # one draw per (path, rate, noise, seed)
    noise = y1 - path.clean(t1)
    assert np.sqrt(np.mean(noise**2)) == pytest.approx(0.5e-3, rel=0.15)
    worst = measure(path, 100.0, 0.5, {"ours": ours, "classic": classic, "absent": None})
    assert worst["absent"] is None
    assert worst["ours"] is not None and worst["classic"] is not None
    # Measured 0.82 mm (ours) and 8.7 mm (the classic fit) on this case.
    assert worst["ours"] < 2.0 < worst["classic"]


def test_without_movement_primitives_the_suite_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "movement_primitives", None)  # import fails
    fit, said = movement_primitives_fit()
    assert fit is None and said.startswith("unavailable: ")
