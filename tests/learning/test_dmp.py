"""DMP (eq. 2-6): reproduction, temporal scaling, new goal and start, slow-down feedback."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning import Dmp, DmpPhase, InvalidInputError, dmp_fit
from server.learning.basis import RbfBasis
from tests.utils import assert_finite, min_jerk

P0_M = np.array([0.30, -0.20, 0.10])
REACH_M = np.array([0.14, 0.0, 0.0])  # the paper's 14 cm reach


@pytest.fixture(params=[1000, 100], ids=["1kHz", "100Hz"])
def demo(request: pytest.FixtureRequest) -> tuple[np.ndarray, np.ndarray]:
    times = np.arange(0.0, 1.0 + 1e-9, 1.0 / request.param)
    return times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M)


def test_reproduces_min_jerk_reach(demo: tuple[np.ndarray, np.ndarray]) -> None:
    times, positions = demo
    dmp = Dmp.fit(times, positions, n_basis=30)
    traj = dmp.rollout(0.001)
    assert_finite(traj.p_d, traj.p_dot_d, traj.p_ddot_d)
    expected = min_jerk(traj.times_s, 1.0, P0_M, P0_M + REACH_M)
    max_err_m = np.linalg.norm(traj.p_d - expected, axis=1).max()
    final_err_m = np.linalg.norm(traj.p_d[-1] - (P0_M + REACH_M))
    assert max_err_m <= 5e-4  # 0.5 mm
    assert final_err_m <= 1e-4  # 0.1 mm


def test_velocity_and_acceleration_match_demo() -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.001)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M))
    traj = dmp.rollout(0.001)
    # Peak speed of a minimum-jerk reach is 1.875 * distance / duration.
    assert abs(np.linalg.norm(traj.p_dot_d, axis=1).max() - 1.875 * 0.14) < 1e-3  # 1 mm/s
    # p_ddot_d is the derivative of p_dot_d (central differences, 1 ms).
    fd = np.gradient(traj.p_dot_d, traj.times_s, axis=0)
    assert np.abs(fd[5:-5] - traj.p_ddot_d[5:-5]).max() < 5e-3  # 5 mm/s^2


def test_non_uniform_sampling() -> None:
    rng = np.random.default_rng(7)
    times = np.sort(np.concatenate([[0.0, 1.0], rng.uniform(0.0, 1.0, 400)]))
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M))
    traj = dmp.rollout(0.001)
    expected = min_jerk(traj.times_s, 1.0, P0_M, P0_M + REACH_M)
    assert np.linalg.norm(traj.p_d - expected, axis=1).max() <= 5e-4  # 0.5 mm


def test_doubling_tau_gives_same_path_in_twice_the_time() -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.001)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M))
    normal = dmp.rollout(0.001)
    slow = dmp.rollout(0.001, tau_s=2.0)
    assert slow.times_s[-1] == pytest.approx(2.0)
    assert np.linalg.norm(slow.p_d[::2] - normal.p_d, axis=1).max() <= 1e-4  # 0.1 mm


@pytest.mark.parametrize(("smoothing", "tolerance_m"), [("none", 1e-6), ("auto", 5e-5)])
def test_new_goal_and_start_move_the_endpoints(smoothing: str, tolerance_m: float) -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.001)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M), smoothing=smoothing)
    new_goal = P0_M + np.array([0.0, 0.14, -0.05])
    new_start = P0_M + np.array([0.02, 0.0, 0.0])
    traj = dmp.rollout(0.001, g=new_goal, y0=new_start, duration_s=1.5)
    np.testing.assert_allclose(traj.p_d[0], new_start, atol=1e-12)
    # At 1.5 tau the transients are gone: the endpoint is the new goal to 1 um with the
    # classic fit. The position fit leaves the last bases, which barely act before tau, a
    # weight of ~1 (measured: 29 um at 1.5 tau): 50 um.
    assert np.linalg.norm(traj.p_d[-1] - new_goal) < tolerance_m
    assert np.linalg.norm(traj.p_dot_d[-1]) < 1e-4  # at rest, < 0.1 mm/s


def test_slow_down_feedback_slows_the_phase() -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.001)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M))
    free = dmp.rollout(0.001)
    held = dmp.rollout(0.001, h=1.0)
    # With h = 1 eq. 4 decays at half the rate: x(t; h=1) = x(t/2; h=0).
    np.testing.assert_allclose(held.x[1000], free.x[500], rtol=1e-9)
    assert held.x[-1] > free.x[-1] * 4  # exp(-1.5) vs exp(-3)
    np.testing.assert_allclose(free.x, DmpPhase(3.0).x_of_time(free.times_s, 1.0), rtol=1e-9)


def test_round_trip_is_exact() -> None:
    times = np.arange(0.0, 1.0 + 1e-9, 0.01)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M), n_basis=12)
    again = Dmp.from_dict(dmp.to_dict())
    assert np.array_equal(again.w, dmp.w)
    assert np.array_equal(again.g, dmp.g) and np.array_equal(again.y0, dmp.y0)
    assert again.to_dict() == dmp.to_dict()


@pytest.mark.parametrize(
    ("times", "positions", "field"),
    [
        ([0.0, 0.5, np.nan], [[0, 0, 0]] * 3, "times"),
        ([0.0, 0.5, 1.0], [[0, 0, 0], [0, np.inf, 0], [1, 0, 0]], "positions"),
        ([0.0, 0.5, 1.0], [[0, 0, 0], [1, 0, 0]], "positions"),
        ([0.0, 0.5, 0.5, 1.0], [[0, 0, 0]] * 4, "times"),
        ([0.0, 1.0, 0.5, 1.5], [[0, 0, 0]] * 4, "times"),
        ([0.0], [[0, 0, 0]], "times"),
        ([0.0, 1.0], [[0, 0, 0]] * 2, "times"),  # was a ValueError of numpy.gradient
    ],
)
def test_bad_demonstrations_name_the_field(times, positions, field) -> None:
    with pytest.raises(InvalidInputError) as info:
        Dmp.fit(times, positions, n_basis=2)
    assert info.value.field == field


def test_fewer_samples_than_bases() -> None:
    times = np.linspace(0.0, 1.0, 10)
    with pytest.raises(InvalidInputError, match="fewer than n_basis") as info:
        Dmp.fit(times, np.zeros((10, 3)), n_basis=30)
    assert info.value.field == "positions"


def test_bad_rollout_arguments() -> None:
    times = np.linspace(0.0, 1.0, 50)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, P0_M, P0_M + REACH_M), n_basis=10)
    for kwargs, field in [
        ({"dt_s": 0.0}, "dt"),
        ({"dt_s": 0.001, "tau_s": -1.0}, "tau"),
        ({"dt_s": 0.001, "g": [0.0, 0.0]}, "g"),
        ({"dt_s": 0.001, "h": -0.5}, "h"),
        ({"dt_s": 0.001, "duration_s": 0.0}, "duration"),
    ]:
        with pytest.raises(InvalidInputError) as info:
            dmp.rollout(**kwargs)
        assert info.value.field == field
    with pytest.raises(InvalidInputError) as info:
        Dmp(w=np.zeros((3, 5)), y0=np.zeros(3), g=np.zeros(3), tau_s=0.0)
    assert info.value.field == "dmp.tau_s"


def test_a_fit_reuses_the_unit_responses_of_its_duration_and_gets_the_same_dmp() -> None:
    """The eq. 2-3 responses to a unit start, goal and weight depend on the DMP's constants and
    duration only: kept between fits, the second fit of a duration integrates nothing and
    gives the DMP a fresh integration gives, to the bit."""
    t = np.linspace(0.0, 1.3, 1301)
    y = min_jerk(t, 1.3, [0.1, 0.0, 0.3], [0.2, 0.05, 0.35])
    dmp_fit.unit_responses.cache_clear()
    fresh = Dmp.fit(t, y)
    misses = dmp_fit.unit_responses.cache_info().misses
    again = Dmp.fit(t, y + 0.01)
    info = dmp_fit.unit_responses.cache_info()
    assert info.misses == misses and info.hits >= 1
    assert np.array_equal(again.w, Dmp.fit(t, y + 0.01).w)
    dmp_fit.unit_responses.cache_clear()
    assert np.array_equal(Dmp.fit(t, y).w, fresh.w)
    kept = dmp_fit.unit_responses(1.3, 0.001, 1300, RbfBasis(30, 3.0), 48.0, 12.0)
    assert not kept.flags.writeable
