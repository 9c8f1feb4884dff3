"""The control experiment of the hammer protocol: one strike speed, two sets of gains.

Figures measured on coman_arm_hammer (low K_p 500 N/m, stiff x 2 = 15,000 N/m) and
iiwa14_hammer at the 1 ms step and at 0.25 ms."""

from __future__ import annotations

import pytest

from server.experiments.hammer import table_top_z_m
from server.experiments.impact import strike
from server.experiments.scored import scaled_stiff
from server.learning.errors import InvalidInputError
from server.learning.robots import load_robot
from tests.utils import iiwa_or_skip


@pytest.fixture(scope="module", params=["coman_arm", "iiwa14"])
def scene(request):
    if request.param == "iiwa14":
        iiwa_or_skip()
    return load_robot(f"{request.param}_hammer")


@pytest.mark.parametrize("timestep_s", [0.001, 0.00025])
def test_at_one_speed_the_first_step_is_the_same_for_any_gains(scene, timestep_s) -> None:
    """K_p 500 vs 15,000 N/m, the face at 0.4 m/s: raw peaks within 5 % (measured 0.96-0.99),
    while over 10 ms the stiff gains push more (low / stiff measured 0.56-0.76)."""
    table = table_top_z_m(scene)
    low = strike(scene, table, scene.gains["low"], 0.4, timestep_s=timestep_s)
    stiff = strike(scene, table, scaled_stiff(scene, 2.0), 0.4, timestep_s=timestep_s)
    assert 0.95 < low.peak_force_n / stiff.peak_force_n <= 1.0
    assert low.smoothed_peak_n < 0.85 * stiff.smoothed_peak_n
    assert low.impulse_ns < 0.75 * stiff.impulse_ns  # measured 0.36-0.54


def test_the_first_step_follows_the_momentum_and_the_solver(scene) -> None:
    """Twice the speed, about twice the raw peak (measured 1.89-1.90). A 4x shorter step
    raises it 2.2-4x (the contact's time constant is two steps; measured 3.97 on coman_arm,
    2.21 on iiwa14, where the penetration at the first detected step differs), while the
    10 ms mean moves by < 10 % (measured 4 % and 1 %)."""
    table, low = table_top_z_m(scene), scene.gains["low"]
    slow, fast = strike(scene, table, low, 0.4), strike(scene, table, low, 0.8)
    fine = strike(scene, table, low, 0.4, timestep_s=0.00025)
    assert 1.7 < fast.peak_force_n / slow.peak_force_n < 2.1
    assert 2.0 < fine.peak_force_n / slow.peak_force_n < 4.5
    assert abs(fine.smoothed_peak_n - slow.smoothed_peak_n) < 0.1 * slow.smoothed_peak_n


def test_a_strike_needs_a_speed_and_a_step() -> None:
    scene = load_robot("coman_arm_hammer")
    table, low = table_top_z_m(scene), scene.gains["low"]
    with pytest.raises(InvalidInputError, match="speed_m_s"):
        strike(scene, table, low, 0.0)
    with pytest.raises(InvalidInputError, match="timestep_s"):
        strike(scene, table, low, 0.4, timestep_s=-1e-3)
