"""The `hammer` protocol end to end on coman_arm (about 6 s): what it reports and how.

Figures measured with the 2 ms table contact (scenes.SCENE_SOLREF), the clamped strike and
the obstacle as a 40 N/mm lower arm (robots.body_region)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.experiments.hammer import PRE_CONTACT_MEAN_ERROR_M, run_hammer, strike_speed_m_s
from server.experiments.scored import mean_after_contact_n, smoothed_peak_n
from server.learning.robots import load_robot

pytestmark = pytest.mark.slow  # the hammer protocol: not in make test-fast

KEYS = {
    "hammer": {
        "iterations",
        "pre_contact_mean_error_cmp_m",
        "pre_contact_mean_error_stiff_m",
        "peak_force_cmp_n",
        "peak_force_stiff_n",
        "ratio",
        "impulse_cmp_ns",
        "impulse_stiff_ns",
        # issue 25: the strike as the first 10 ms after contact, the impulse, the speed
        "mean_force_10ms_after_contact_cmp_n",
        "mean_force_10ms_after_contact_stiff_n",
        "ratio_mean_10ms_after_contact",
        "impulse_ratio",
        "strike_speed_cmp_m_s",
        "strike_speed_stiff_m_s",
    },
    "obstacle": {"peak_force_cmp_n", "peak_force_stiff_n", "ratio"},
}


@pytest.fixture(scope="module")
def report():
    return run_hammer(load_robot("coman_arm"))


def test_report_has_the_issue_keys(report) -> None:
    data = json.loads(json.dumps(report.to_dict()))  # plain JSON
    for section, keys in KEYS.items():
        assert keys <= set(data[section]), keys - set(data[section])
        assert all(np.isfinite(data[section][k]) for k in keys)
    hammer = data["hammer"]  # on coman_arm every stiff run meets the CMP's error it was tuned to
    for matched in (
        hammer,
        hammer["learned_in_air"],
        hammer["learned_free_space"],
        data["obstacle"],
    ):
        assert matched["stiff_matched"] is True


def test_the_tp_is_learned_without_a_model_of_the_hammer(report) -> None:
    errors = [log.mean_error_m for log in report.learning.trace]
    assert report.learning.converged, report.learning.stop_reason
    assert errors[0] > 3 * PRE_CONTACT_MEAN_ERROR_M  # zero TP: measured 4.9 mm pre-contact
    assert report.learning.iterations >= 2  # measured 4
    assert errors[-1] < PRE_CONTACT_MEAN_ERROR_M  # the stored TP, fixed


def test_stiff_is_matched_to_the_cmp_before_contact(report) -> None:
    cmp, stiff = report.cmp.mean_error_m, report.stiff.mean_error_m
    assert abs(stiff - cmp) < 0.01 * cmp  # 1 %: the bisection's match
    assert report.stiff.gains.kp_n_per_m > 10 * report.cmp.gains.kp_n_per_m  # it is stiff


def test_both_controllers_hit_the_table(report) -> None:
    n_pre = report.pre_contact_steps
    air = report.learned_in_air
    for outcome in (report.cmp, report.stiff, air.cmp, air.stiff):
        force = outcome.record.contact_force_n
        assert outcome.peak_force_n > 50.0 and outcome.impulse_ns > 0.3  # N, N s (min 0.6)
        assert not force[: n_pre - 50].any()  # no contact until the last 50 ms before


def test_learned_on_the_table_the_cmp_strikes_faster(report) -> None:
    """Eq. 13 learns from the contact phase (the table holds the arm up and stops the face
    while the desired path goes on), so at the matched pre-contact error the CMP strikes at
    0.88 m/s against stiff's 0.36 m/s, and its peaks are higher: raw 936 vs 572 N, 10 ms
    mean 170 vs 141 N. The goal (<= 0.5) is not met in this comparison; these bounds hold
    the measured figures."""
    cmp, stiff = report.cmp, report.stiff
    assert strike_speed_m_s(cmp.record) > 2.0 * strike_speed_m_s(stiff.record)
    assert 1.3 < cmp.peak_force_n / stiff.peak_force_n < 2.0  # measured 1.64
    assert 1.0 < cmp.smoothed_peak_n / stiff.smoothed_peak_n < 1.5  # measured 1.21


def test_at_equal_strike_speed_the_cmp_halves_the_force(report) -> None:
    """Learned in the air, both strike at about the demonstrated speed (0.33 vs 0.38 m/s);
    the 10 ms mean force of the CMP is 0.34 x stiff's (46 vs 136 N): the goal, on the force
    a sensor reports. The raw 1 ms peak is the impact's momentum over the 2 ms contact,
    inertial, and is not halved (0.79: 392 vs 495 N)."""
    cmp, stiff = report.learned_in_air.cmp, report.learned_in_air.stiff
    assert abs(stiff.mean_error_m - cmp.mean_error_m) < 0.01 * cmp.mean_error_m
    v_cmp, v_stiff = strike_speed_m_s(cmp.record), strike_speed_m_s(stiff.record)
    assert abs(v_cmp - v_stiff) < 0.2 * v_stiff  # m/s: equal within 20 % (measured 13 %)
    assert cmp.smoothed_peak_n < 0.5 * stiff.smoothed_peak_n  # the goal; measured 0.34
    assert 0.6 < cmp.peak_force_n / stiff.peak_force_n < 1.0  # raw: measured 0.79


def test_into_a_lower_arm_the_cmp_pushes_a_fraction_of_stiff(report) -> None:
    """Free-space errors matched, into the obstacle (ISO/TS 15066's 40 N/mm lower arm): the
    CMP's peak is 0.21 x stiff's (92 vs 439 N), the goal; its impulse 0.15 x (17 vs 112 N s).
    The CMP's TP with the stiff gains pushes as stiff does (360 N): the gains make it."""
    runs = report.obstacle
    cmp, stiff = runs.cmp, runs.stiff
    assert abs(stiff.mean_error_m - cmp.mean_error_m) < 0.01 * cmp.mean_error_m
    assert cmp.peak_force_n < 0.5 * stiff.peak_force_n  # the goal; measured 0.21
    assert cmp.impulse_ns < 0.3 * stiff.impulse_ns  # measured 0.15
    assert runs.tp_stiff.peak_force_n > 0.6 * stiff.peak_force_n  # measured 0.82


def test_into_the_rigid_box_the_first_step_is_inertial(report) -> None:
    """The same box rigid (2 ms contact): both first-step peaks are the arm's momentum over
    the solver's time constant (826 vs 831 N), so the raw ratio is about 1; the 10 ms mean
    and the impulse still show the gains (99 vs 425 N: 0.23; 18 vs 160 N s)."""
    cmp, stiff = report.obstacle.rigid_cmp, report.obstacle.rigid_stiff
    assert 0.9 < cmp.peak_force_n / stiff.peak_force_n < 1.1  # measured 0.99
    assert cmp.smoothed_peak_n < 0.5 * stiff.smoothed_peak_n  # measured 0.23
    assert cmp.impulse_ns < 0.2 * stiff.impulse_ns  # measured 0.11


def test_stopped_at_first_contact_it_strikes_as_demonstrated(report) -> None:
    """The opt-in (learn_in_contact false), learned on the table: the CMP strikes at the
    demonstrated speed (0.47 m/s; demonstration 0.48), faster than its matched stiff
    controller (0.39), and its raw peak ratio is that speed ratio (1.19 vs 1.21): at a rigid
    table the first step's force is the momentum's. Over 10 ms it is 0.53 x stiff's."""
    free = report.learned_free_space
    assert abs(free.stiff.mean_error_m - free.cmp.mean_error_m) < 0.01 * free.cmp.mean_error_m
    v_cmp, v_stiff = strike_speed_m_s(free.cmp.record), strike_speed_m_s(free.stiff.record)
    assert abs(v_cmp - 0.48) < 0.05
    raw = free.cmp.peak_force_n / free.stiff.peak_force_n
    assert abs(raw - v_cmp / v_stiff) < 0.1 * v_cmp / v_stiff  # measured 1.19 vs 1.21
    assert 0.4 < free.cmp.smoothed_peak_n / free.stiff.smoothed_peak_n < 0.7  # measured 0.53
    # The 10 ms from first contact: 72 vs 136 N (0.53, the peak's window here), the impulse
    # 3.0 vs 8.7 N s (0.34).
    data = report.to_dict()["hammer"]["learned_free_space"]
    assert 0.4 < data["ratio_mean_10ms_after_contact"] < 0.7  # measured 0.528
    assert data["mean_force_10ms_after_contact_cmp_n"] <= free.cmp.smoothed_peak_n
    assert 0.2 < data["impulse_ratio"] < 0.5  # measured 0.34


def test_at_the_demonstrated_speed_the_gains_do_not_set_the_first_step(report) -> None:
    """The control experiment: low and matched stiff gains (K_p 500 vs 16,785 N/m) striking
    at the demonstration's 0.48 m/s from one state: raw peaks 737 vs 755 N (0.98); the 10 ms
    mean (0.68) and the impulse (0.40) show the gains."""
    same = report.equal_speed.to_dict()
    assert abs(same["strike_speed_m_s"] - 0.48) < 0.01  # m/s: measured 0.483
    assert same["kp_stiff_n_per_m"] == report.stiff.gains.kp_n_per_m
    assert 0.93 < same["ratio"] <= 1.0
    assert 0.5 < same["ratio_10ms"] < 0.85
    assert same["impulse_low_ns"] < 0.6 * same["impulse_stiff_ns"]


def test_mean_after_contact_is_taken_from_the_first_contact() -> None:
    force_n = np.zeros(40)
    force_n[5:8] = [10.0, 40.0, 10.0]  # a first touch, then a larger push 20 steps later
    force_n[27:37] = 100.0
    assert mean_after_contact_n(force_n) == 6.0  # (10 + 40 + 10) N / 10 steps
    assert smoothed_peak_n(force_n) == 100.0  # the peak window is the later push
    assert mean_after_contact_n(np.zeros(40)) == 0.0  # no contact
    assert mean_after_contact_n(force_n[:7]) == 5.0  # cut short: the missing steps count 0
