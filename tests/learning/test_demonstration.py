"""Demonstrations as measurements: noisy, sampled any way, several at once (issue 22)."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning import Dmp, InvalidInputError
from server.learning.demonstration import Demonstration, fit_dmp
from tests.utils import min_jerk

HOME_M = np.array([0.16, -0.14, -0.21])
DURATION_S = 1.5


def curved_path(times_s: np.ndarray, duration_s: float = DURATION_S, bump_m: float = 0.0):
    """A 3-D path from rest to rest: 12 cm out, a 6 cm bow sideways and an up-down wave of
    5 cm. ``bump_m`` bends it further sideways at mid-time. Shape (n, 3) [m]."""
    u = np.clip(times_s / duration_s, 0.0, 1.0)
    s = 10 * u**3 - 15 * u**4 + 6 * u**5
    side = (0.06 + bump_m * np.sin(np.pi * s)) * np.sin(np.pi * s)
    return HOME_M + np.stack([0.12 * s, side, 0.05 * np.sin(2 * np.pi * s)], axis=1)


def rollout_error_m(dmp: Dmp, clean, duration_s: float = DURATION_S) -> np.ndarray:
    """Distance of the DMP's 1 ms rollout from ``clean(t)`` at every step. Shape (L,) [m]."""
    traj = dmp.rollout(0.001)
    t = traj.times_s[traj.times_s <= duration_s + 1e-9]
    return np.linalg.norm(traj.p_d[: t.size] - clean(t), axis=1)


def noisy(rate_hz: float, sigma_m: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    times = np.arange(0.0, DURATION_S + 0.5 / rate_hz, 1.0 / rate_hz)
    rng = np.random.default_rng(seed)
    return times, curved_path(times) + rng.normal(0.0, sigma_m, (times.size, 3))


# The goal: within 2 mm of the clean path at <= 0.5 mm of noise, 4 mm at 1 mm.
GOAL_M = {0.2e-3: 2e-3, 0.5e-3: 2e-3, 1e-3: 4e-3}


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 1000.0])
@pytest.mark.parametrize("sigma_m", sorted(GOAL_M))
def test_a_noisy_recording_is_fitted_close_to_the_clean_path(rate_hz, sigma_m) -> None:
    worst = 0.0
    for seed in range(3):
        times, positions = noisy(rate_hz, sigma_m, seed)
        worst = max(worst, float(rollout_error_m(Dmp.fit(times, positions), curved_path).max()))
    assert worst <= GOAL_M[sigma_m]
    # Measured: 0.13-0.32 mm at 0.2 mm of noise, 0.36-0.88 at 0.5, 0.6-2.7 at 1 mm.


@pytest.mark.parametrize("rate_hz", [250.0, 1000.0])
def test_the_classic_fit_fails_on_the_same_noise(rate_hz) -> None:
    # Why smoothing exists: finite differences of raw samples amplify the noise by 1/dt^2.
    times, positions = noisy(rate_hz, 0.5e-3, 0)
    error = rollout_error_m(Dmp.fit(times, positions, smoothing="none"), curved_path).max()
    assert error > 10e-3  # measured 40-112 mm: more than 10 mm


@pytest.mark.parametrize("rate_hz", [100.0, 250.0, 1000.0])
def test_a_clean_demonstration_fits_as_well_as_the_classic_fit(rate_hz) -> None:
    times = np.arange(0.0, DURATION_S + 0.5 / rate_hz, 1.0 / rate_hz)
    positions = curved_path(times)
    auto = rollout_error_m(Dmp.fit(times, positions), curved_path)
    classic = rollout_error_m(Dmp.fit(times, positions, smoothing="none"), curved_path)
    assert auto.max() <= 1.1 * classic.max()  # within 10 % (measured: 7 um against 9-48 um)
    assert np.sqrt(np.mean(auto**2)) <= 1.1 * np.sqrt(np.mean(classic**2))


def test_a_window_smooths_before_the_fit() -> None:
    times, positions = noisy(1000.0, 1e-3, 4)
    dmp, report = fit_dmp([Demonstration.of(times, positions)], smoothing=0.05)
    assert rollout_error_m(dmp, curved_path).max() <= 4e-3
    # What a 50 ms window removes is mostly the noise: its rms per axis is close to 1 mm.
    assert 0.8e-3 <= report.noise_rms_m <= 1.05e-3
    assert report.smoothing == 0.05


@pytest.mark.parametrize("sigma_m", [0.2e-3, 0.5e-3, 1e-3])
def test_the_report_estimates_the_noise(sigma_m) -> None:
    times, positions = noisy(250.0, sigma_m, 5)
    _dmp, report = fit_dmp([Demonstration.of(times, positions)])
    assert report.noise_rms_m == pytest.approx(sigma_m, rel=0.15)
    # A sample's distance from the path is the noise in 3-D: sqrt(3) sigma rms.
    assert report.residual_rms_m == pytest.approx(np.sqrt(3) * sigma_m, rel=0.15)
    assert report.n_samples == times.size and report.n_demonstrations == 1


def test_the_classic_fit_assumes_no_noise() -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.001)
    demo = Demonstration.of(times, min_jerk(times, 1.0, HOME_M, HOME_M + np.array([0.14, 0, 0])))
    _dmp, report = fit_dmp([demo], smoothing="none")
    assert report.noise_rms_m == 0.0
    assert report.residual_max_m < 1e-4  # the classic fit of a clean reach: < 0.1 mm


def test_one_demonstration_gives_the_dmp_of_dmp_fit() -> None:
    times, positions = noisy(250.0, 0.5e-3, 6)
    dmp, _report = fit_dmp([Demonstration.of(times, positions)])
    assert dmp.to_dict() == Dmp.fit(times, positions).to_dict()
    # A recording's clock may start anywhere (here at 12.5 s): only rounding differs.
    shifted, _report = fit_dmp([Demonstration.of(times + 12.5, positions)])
    np.testing.assert_allclose(shifted.w, dmp.w, rtol=1e-6, atol=1e-6)


def test_two_demonstrations_that_disagree_give_their_mean_and_their_spread() -> None:
    # Recorded at different rates and paces, 1 cm apart at mid-time (+-5 mm sideways).
    slow_s, quick_s = 1.7, 1.5
    t_slow = np.arange(0.0, slow_s + 1e-9, 0.01)  # 100 Hz
    t_quick = np.arange(0.0, quick_s + 1e-9, 0.001)  # 1 kHz
    left = Demonstration.of(t_slow, curved_path(t_slow, slow_s, bump_m=0.005))
    right = Demonstration.of(t_quick + 4.0, curved_path(t_quick, quick_s, bump_m=-0.005))
    dmp, report = fit_dmp([left, right])
    assert dmp.tau_s == pytest.approx(0.5 * (slow_s + quick_s))
    # Each weighs the same whatever its rate: both lie 5 mm from the fit at most (+-10 %).
    for spread_max in report.spread_max_m:
        assert spread_max == pytest.approx(5e-3, rel=0.1)
    assert report.spread_mean_m[0] == pytest.approx(report.spread_mean_m[1], rel=0.1)
    # The fitted path is the one between them: within 0.5 mm of the unbent path.
    middle = rollout_error_m(dmp, lambda t: curved_path(t, dmp.tau_s), dmp.tau_s)
    assert middle.max() <= 5e-4
    assert report.durations_s == (pytest.approx(slow_s), pytest.approx(quick_s))


@pytest.mark.parametrize(
    ("smoothing", "message"),
    [
        ("spline", "must be 'auto', 'none' or a window"),
        (0.0, "window must lie in"),
        (-1.0, "window must lie in"),
        (float("nan"), "window must lie in"),
        (True, "must be 'auto', 'none' or a number"),
        (0.002, "needs >= 5"),  # 2 ms at 1 kHz: 3 samples
        (5.0, "longer than the demonstration"),
    ],
)
def test_bad_smoothing_is_named(smoothing, message) -> None:
    times, positions = noisy(1000.0, 0.2e-3, 7)
    with pytest.raises(InvalidInputError, match=message) as info:
        fit_dmp([Demonstration.of(times, positions)], smoothing=smoothing)
    assert info.value.field == "smoothing"


def test_bad_demonstrations_are_named_by_index() -> None:
    times, positions = noisy(250.0, 0.0, 8)
    good = Demonstration.of(times, positions)
    with pytest.raises(InvalidInputError) as info:
        fit_dmp([good, Demonstration.of(times[:20], positions[:20])])
    assert info.value.field == "demonstrations.1.positions"  # fewer samples than bases
    with pytest.raises(InvalidInputError) as info:
        fit_dmp([good, good], smoothing="none")
    assert info.value.field == "smoothing"
    with pytest.raises(InvalidInputError) as info:
        fit_dmp([])
    assert info.value.field == "demonstrations"
    with pytest.raises(InvalidInputError) as info:
        Demonstration.of(times, positions[:, :2])
    assert info.value.field == "positions"
