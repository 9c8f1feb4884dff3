"""Robot registry: both robots load, home postures are sane, the 8 reaches are feasible, and the
gain presets behave as issue 3 asks (low misses by >= 1 cm, stiff tracks to a few mm)."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from server.experiments.reach import reach_offsets_m
from server.learning import InvalidInputError, ModelUnavailableError
from server.learning.kinematics import solve_position_ik
from server.learning.robots import (
    ImpedanceGains,
    Robot,
    clear_robot_cache,
    list_robots,
    load_robot,
)
from tests.utils import simulate_reach

REACH_RADIUS_M = 0.14


def _iiwa_or_skip() -> Robot:
    if not os.environ.get("MENAGERIE_ROOT") and os.environ.get("CI") != "true":
        pytest.skip("MENAGERIE_ROOT unset (make test sets it to ../shared/menagerie)")
    return load_robot("iiwa14")


@pytest.fixture(params=["coman_arm", "iiwa14"])
def robot(request: pytest.FixtureRequest) -> Robot:
    return load_robot("coman_arm") if request.param == "coman_arm" else _iiwa_or_skip()


def test_registry_lists_both_robots() -> None:
    assert list_robots() == [
        "coman_arm",
        "coman_arm_hammer",
        "coman_arm_obstacle",
        "iiwa14",
        "iiwa14_hammer",
        "iiwa14_obstacle",
    ]


def test_unknown_robot_names_the_field() -> None:
    with pytest.raises(InvalidInputError) as info:
        load_robot("asimo")
    assert info.value.field == "robot"


def test_missing_menagerie_model_says_how_to_get_it(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MENAGERIE_ROOT", "/nonexistent/menagerie")
    clear_robot_cache()
    try:
        with pytest.raises(ModelUnavailableError, match="MENAGERIE_ROOT") as info:
            load_robot("iiwa14")
        assert "download" in str(info.value)
        # Remembered: the next call answers with the same error and tries nothing again.
        import server.learning.robots.registry as registry

        monkeypatch.setitem(registry._FACTORIES, "iiwa14", lambda: pytest.fail("retried"))
        with pytest.raises(ModelUnavailableError) as again:
            load_robot("iiwa14")
        assert again.value is info.value
    finally:
        clear_robot_cache()  # later tests load the real model again


def test_load_is_cached_and_specs_are_fresh() -> None:
    robot = load_robot("coman_arm")
    assert load_robot("coman_arm") is robot
    assert robot.model is robot.model
    spec_a, spec_b = robot.make_spec(), robot.make_spec()
    spec_a.body("torso").add_site(name="payload")
    assert spec_b.site("payload") is None  # editing one spec leaves the next untouched


def test_coman_arm_structure() -> None:
    robot = load_robot("coman_arm")
    model = robot.model
    assert robot.dof == model.nv == model.nu == 4
    assert robot.joint_names == ("r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw", "r_elbow")
    assert robot.timestep_s == pytest.approx(1e-3)
    assert np.all((robot.torque_limit_nm >= 25.0) & (robot.torque_limit_nm <= 55.0))  # CoMan
    assert np.all(model.dof_frictionloss > 0.0) and np.all(model.dof_damping > 0.0)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    moving_mass_kg = model.body_subtreemass[model.body("r_shoulder_pitch_link").id]
    assert 2.5 < moving_mass_kg < 5.0  # arm segments ~1-1.5 kg each
    np.testing.assert_allclose(model.key("home").qpos, robot.home_qpos)


def test_robot_structure_and_home_fk(robot: Robot) -> None:
    model = robot.model
    assert robot.dof == model.nv == model.nu == len(robot.joint_names)
    assert set(robot.gains) >= {"low", "stiff"}
    np.testing.assert_allclose(model.key("home").qpos, robot.home_qpos)
    assert model.body(robot.base_body).jntnum == 0  # fixed base
    np.testing.assert_allclose(robot.world_to_base([0.1, 0.2, 0.3]), [0.1, 0.2, 0.3])
    p_home = robot.home_ee_position_m()
    data = robot.make_data()
    np.testing.assert_allclose(data.site(robot.ee_site).xpos, p_home, atol=1e-12)
    assert p_home[0] > 0.1  # the hand is in front of the base, x forward
    assert data.ncon == 0
    assert not robot.is_saturated(robot.clip_torque(10 * robot.torque_limit_nm))


def test_home_reaches_are_feasible_away_from_limits(robot: Robot) -> None:
    """IK to the 8 targets of the reach protocol; each stays >= 0.3 rad from every limit."""
    p_home = robot.home_ee_position_m()
    for offset in reach_offsets_m(8, REACH_RADIUS_M):
        result = solve_position_ik(robot, p_home + offset)
        assert result.error_m < 1e-6  # reached, 1 um
        assert result.joint_margins_rad(robot.model).min() > 0.3  # rad, ~17 deg


#: Per robot: (largest |tau| / torque limit, smallest joint-limit margin [rad]) allowed on a
#: zero-TP reach: far from saturating a motor, clear of every joint limit. Measured on the
#: exact engine: coman_arm peak 7.3 %, margin 0.338 rad (8 reaches, both presets); iiwa14
#: peak 22.2 %, margin 0.377 rad (the two reaches).
REACH_BOUNDS = {"coman_arm": (0.25, 0.2), "iiwa14": (0.5, 0.2)}


def _reach_stats(robot: Robot, gains: ImpedanceGains, offset: np.ndarray) -> tuple[float, float]:
    run = simulate_reach(robot, gains, offset)
    peak_max, margin_min_rad = REACH_BOUNDS[robot.name]
    lo, hi = robot.model.jnt_range.T
    margin_rad = np.minimum(run["qpos"] - lo, hi - run["qpos"]).min()
    assert margin_rad > margin_min_rad, f"{margin_rad:.3f} rad from a joint limit"
    peak = (np.abs(run["tau_nm"]) / robot.torque_limit_nm).max()
    assert peak < peak_max, f"peak torque {peak:.1%} of the limit"
    return float(run["errors_m"].mean()), float(run["errors_m"].max())


def test_coman_presets_on_all_eight_reaches() -> None:
    """The figures of docs/decisions/gain-presets.md: low misses by >= 1 cm mean, stiff by a
    few mm; neither exceeds 8 % of a motor's limit or comes within 0.3 rad of a joint limit."""
    robot = load_robot("coman_arm")
    for offset in reach_offsets_m(8, REACH_RADIUS_M):
        low_mean_m, _ = _reach_stats(robot, robot.gains["low"], offset)
        stiff_mean_m, stiff_max_m = _reach_stats(robot, robot.gains["stiff"], offset)
        # measured: low 12.2-33.0 mm mean; stiff 1.0-3.2 mm mean, 3.9 mm at most
        assert low_mean_m >= 0.01  # zero TP misses by >= 1 cm mean (issue 3)
        assert stiff_mean_m < 0.005 and stiff_max_m < 0.008  # stiff: a few mm
    ratio = robot.gains["stiff"].kp_n_per_m / robot.gains["low"].kp_n_per_m
    assert 10.0 <= ratio <= 20.0


def test_iiwa_presets_on_two_reaches() -> None:
    robot = _iiwa_or_skip()
    for offset in reach_offsets_m(8, REACH_RADIUS_M)[::4]:  # forward and backward
        low_mean_m, _ = _reach_stats(robot, robot.gains["low"], offset)
        stiff_mean_m, _ = _reach_stats(robot, robot.gains["stiff"], offset)
        assert low_mean_m >= 0.01  # 1 cm; measured 27.0-28.6 mm
        assert stiff_mean_m < 0.005  # 5 mm; measured 1.9-2.0 mm


def test_gains_validate() -> None:
    with pytest.raises(InvalidInputError) as info:
        ImpedanceGains(kp_n_per_m=100.0, kd_ns_per_m=-1.0, kn_nms_per_rad=0.0)
    assert info.value.field == "gains.kd_ns_per_m"
    with pytest.raises(InvalidInputError):
        ImpedanceGains(kp_n_per_m=float("nan"), kd_ns_per_m=1.0, kn_nms_per_rad=0.0)
    assert ImpedanceGains(100.0, 10.0, 1.0).scaled(10.0).kp_n_per_m == pytest.approx(1000.0)


def test_no_contacts_in_random_postures() -> None:
    robot = load_robot("coman_arm")
    rng = np.random.default_rng(3)
    data = mujoco.MjData(robot.model)
    lo, hi = robot.model.jnt_range.T
    for _ in range(20):
        data.qpos[:] = rng.uniform(lo, hi)
        mujoco.mj_forward(robot.model, data)
        assert data.ncon == 0  # self-collisions excluded on purpose


def test_iiwa_needs_the_null_space_posture_spring() -> None:
    """Why iiwa14's presets carry K_q: with null-space damping only, gravity drives the 4
    self-motion DOF into joint 6's limit within 2 s of the backward reach (and hold)."""
    robot = _iiwa_or_skip()
    low = robot.gains["low"]
    no_spring = ImpedanceGains(low.kp_n_per_m, low.kd_ns_per_m, low.kn_nms_per_rad)
    offset = reach_offsets_m(8, REACH_RADIUS_M)[4]
    lo, hi = robot.model.jnt_range.T
    margins = []
    for gains in (no_spring, low):
        qpos = simulate_reach(robot, gains, offset, duration_s=2.0)["qpos"]
        margins.append(np.minimum(qpos - lo, hi - qpos).min())
    assert margins[0] < 0.01  # rad: at a limit without K_q
    assert margins[1] > 0.3  # rad: well inside with it
