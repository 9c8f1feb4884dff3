"""Gains by rule (server/learning/robots/gain_rule.py) on five arms: the rule's own
quantities, the measured presets of the two built-in arms beside it, and the armature
floor measured to be what keeps the explicit 1 kHz loop stable."""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np
import pytest

from server.learning.robots import ImpedanceGains, load_robot
from server.learning.robots.bundle import ModelBundle
from server.learning.robots.convert import ConversionOptions
from server.learning.robots.gain_rule import (
    CAP_ERROR_M,
    F_LOW_HZ,
    STABILITY_MARGIN,
    gains_by_rule,
)
from server.learning.robots.registered import RobotDefinition, define_robot, robot_from_definition
from tests.robot_models import SHARED_ARMS, shared_arm_path
from tests.utils import simulate_reach

BUILT_IN = ("coman_arm", "iiwa14")


def _built_in(name: str):
    if name == "iiwa14" and not os.environ.get("MENAGERIE_ROOT"):
        pytest.skip("MENAGERIE_ROOT unset")
    return load_robot(name)


def _shared(name: str) -> tuple[ModelBundle, RobotDefinition]:
    bundle = ModelBundle.from_file(shared_arm_path(name))
    arm = SHARED_ARMS[name]
    options = ConversionOptions(ee_body=arm["ee_body"], home_qpos=arm.get("home"))
    return bundle, define_robot(bundle, options, source="mjcf")


def _rule_of(name: str) -> tuple[dict[str, ImpedanceGains], dict, dict, list[str]]:
    """(presets, dynamics, stability, capped) of the rule on arm ``name``."""
    if name in BUILT_IN:
        robot = _built_in(name)
        rule = gains_by_rule(
            robot.model, robot.home_qpos, robot.ee_site_id, robot.torque_limit_nm, 1e-3
        ).to_dict()
    else:
        rule = dict(_shared(name)[1].rule)
    presets = {p: ImpedanceGains(**rule[p]) for p in ("low", "stiff")}
    return presets, rule["dynamics"], rule["stability"], list(rule["capped"])


@pytest.mark.parametrize("name", [*BUILT_IN, *SHARED_ARMS])
def test_the_rule_on_five_arms(name: str) -> None:
    presets, dyn, stability, capped = _rule_of(name)
    low, stiff = presets["low"], presets["stiff"]
    heaviest = dyn["lambda_kg"][2]
    f_hz = np.sqrt(low.kp_n_per_m / heaviest) / (2 * np.pi)
    if "low.kp_n_per_m (motor limits)" in capped:
        # a 5 cm error's force is what the motors give in their weakest direction
        assert low.kp_n_per_m * CAP_ERROR_M["low"] == pytest.approx(dyn["force_capacity_n"])
        assert 2.0 < f_hz < F_LOW_HZ  # measured 2.64-2.73 Hz on the Panda, UR5e, Kinova
    else:
        assert f_hz == pytest.approx(F_LOW_HZ)
    zeta = low.kd_ns_per_m / (2 * np.sqrt(low.kp_n_per_m * heaviest))
    assert zeta == pytest.approx(1.0)  # critical along the heaviest direction
    assert 5.0 <= stiff.kp_n_per_m / low.kp_n_per_m <= 15.0  # "about 10x"
    assert stability["low"] <= STABILITY_MARGIN["low"] + 1e-9  # dt eig(M^-1 D) <= 0.5
    assert stability["stiff"] <= STABILITY_MARGIN["stiff"] + 1e-9
    # stated ranges for arms of 3.5-30 kg: measured K_p 840-3826 N/m, K_n 1.1-16 N m s/rad,
    # K_q 9-52 N m/rad
    assert 300.0 < low.kp_n_per_m < 5000.0
    assert 0.5 < low.kn_nms_per_rad < 20.0
    assert 0.0 <= low.kq_nm_per_rad < 60.0
    assert low.kn_nms_per_rad == stiff.kn_nms_per_rad and low.kq_nm_per_rad == stiff.kq_nm_per_rad


@pytest.mark.parametrize("name", BUILT_IN)
def test_the_rule_beside_the_measured_presets(name: str) -> None:
    """K_p and K_n within 2x of the measured presets; K_d within 2x on iiwa14, 2.45x above
    on coman_arm, whose measured low preset is underdamped along its heaviest direction
    (zeta 0.53; its 0.5-0.8 N m Coulomb friction damps it too)."""
    measured = _built_in(name).gains
    rule, _, _, _ = _rule_of(name)
    for preset in ("low", "stiff"):
        ratio_kp = rule[preset].kp_n_per_m / measured[preset].kp_n_per_m
        assert 0.5 <= ratio_kp <= 2.0, (preset, ratio_kp)  # measured 1.69 / 0.875
    ratio_kn = rule["low"].kn_nms_per_rad / measured["low"].kn_nms_per_rad
    assert 0.5 <= ratio_kn <= 2.0  # measured 1.13 / 1.60
    ratio_kd = rule["low"].kd_ns_per_m / measured["low"].kd_ns_per_m
    assert (2.0 < ratio_kd < 2.6) if name == "coman_arm" else (0.5 <= ratio_kd <= 2.0)


def test_built_in_arms_keep_their_measured_presets() -> None:
    from server.learning.robots import coman_arm

    assert load_robot("coman_arm").gains == coman_arm.GAINS
    assert load_robot("coman_arm").source == "built-in"


def _torque_steps_nm(robot) -> np.ndarray:
    """|tau(k+1) - tau(k)| (largest joint) along a zero-TP 14 cm reach. Shape (n - 1,) [N m]."""
    run = simulate_reach(robot, robot.gains["low"], np.array([0.14, 0.0, 0.0]))
    assert np.isfinite(run["errors_m"]).all()
    return np.asarray(np.abs(np.diff(run["tau_nm"], axis=0)).max(axis=1))


def test_without_the_armature_floor_the_kinova_loop_chatters() -> None:
    """The floor's reason, measured: the Kinova Gen3's file has no armature; with the rule's
    low gains and none, dt eig(M^-1 D) is ~6 (> 2, unstable): the motors chatter from limit
    to limit every step (the median step is 64 N m = 2 x 32 N m, saturated 99.5 % of the
    time; the clipping keeps it bounded). With the floor (7e-3 kg m^2): 0.005 N m."""
    bundle, definition = _shared("kinova3")
    robot = robot_from_definition("kinova3", bundle, definition)
    assert np.median(_torque_steps_nm(robot)) < 0.05  # N m per 1 ms step
    bare_conversion = replace(definition.conversion, armature_kg_m2=(0.0,) * robot.dof)
    bare = robot_from_definition("kinova3", bundle, replace(definition, conversion=bare_conversion))
    assert np.median(_torque_steps_nm(bare)) > 2 * 13.0  # limit to limit on a 13 N m wrist
