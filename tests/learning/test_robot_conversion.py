"""The conversion of a user's MJCF (server/learning/robots/convert.py): what it changes, and
each refusal with its message."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.learning.robots.bundle import ModelBundle
from server.learning.robots.convert import (
    BASE_SITE,
    EE_SITE,
    TIMESTEP_S,
    ConversionError,
    ConversionOptions,
    apply_conversion,
    plan_conversion,
)
from server.learning.robots.registered import define_robot, robot_from_definition
from tests.robot_models import HOME, TINY_ARM, tiny_arm_zip

OPTIONS = ConversionOptions(ee_site="tool", home_qpos=HOME)


def _spec(xml: str = TINY_ARM) -> mujoco.MjSpec:
    return ModelBundle.from_zip(tiny_arm_zip(xml)).spec()


def _refused(xml: str = TINY_ARM, options: ConversionOptions = OPTIONS) -> str:
    with pytest.raises(ConversionError) as info:
        plan_conversion(_spec(xml), options)
    return str(info.value)


def test_servos_become_motors_at_the_control_period() -> None:
    conversion = plan_conversion(_spec(), OPTIONS)
    # position servos -> their forcerange (40 N m); motors keep gear x ctrlrange (25, 8)
    assert conversion.torque_limit_nm == (40.0, 40.0, 25.0, 8.0)
    assert conversion.joint_names == ("shoulder_pitch", "shoulder_roll", "elbow", "wrist")
    assert conversion.base_body == "base"  # the fixed body the first joint hangs from
    model = apply_conversion(_spec(), conversion).compile()
    assert model.opt.timestep == TIMESTEP_S
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.nu == 4
    for a in range(model.nu):
        assert model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
        assert model.actuator_gainprm[a, 0] == 1.0 and model.actuator_gear[a, 0] == 1.0
        assert model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE  # no kp, kv left
        assert model.actuator_trnid[a, 0] == a  # motor a drives joint a
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], [40, 40, 25, 8])
    np.testing.assert_allclose(model.key("home").qpos, HOME)
    assert model.nkey == 1 and not np.any(model.key("home").ctrl)
    assert model.site(BASE_SITE).id >= 0
    assert model.nexclude == 4  # base-upper, upper-upper_roll, upper_roll-fore, fore-hand


def test_an_end_effector_body_gets_a_site_and_armature_is_floored() -> None:
    bundle = ModelBundle.from_zip(tiny_arm_zip())
    definition = define_robot(
        bundle, ConversionOptions(ee_body="hand", home_qpos=HOME), source="mjcf"
    )
    floor = definition.rule["armature_floor_kg_m2"]
    # measured 1.3e-3 kg m^2: the file has none, and the rule's presets need some at 1 ms
    assert 1e-4 < floor < 1e-2
    assert definition.conversion.armature_kg_m2 == (floor,) * 4
    robot = robot_from_definition("tiny", bundle, definition)
    assert robot.ee_site == EE_SITE
    data = robot.make_data()
    np.testing.assert_allclose(data.site(EE_SITE).xpos, data.body("hand").xpos)
    np.testing.assert_allclose(robot.model.dof_armature, floor)
    assert robot.model_sha256 == bundle.sha256 and robot.source == "mjcf"


def test_armature_the_file_gives_is_kept() -> None:
    heavy = TINY_ARM.replace('damping="0.05"', 'damping="0.05" armature="0.3"')
    bundle = ModelBundle.from_zip(tiny_arm_zip(heavy))
    definition = define_robot(bundle, OPTIONS, source="mjcf")
    armature = definition.conversion.armature_kg_m2
    assert armature is not None and armature[3] == 0.3
    floor = definition.rule["armature_floor_kg_m2"]
    assert armature[:3] == (floor,) * 3  # the floor only where the file has none


def test_home_comes_from_the_keyframe_when_not_given() -> None:
    keyed = TINY_ARM.replace(
        "</mujoco>",
        '<keyframe><key name="home" qpos="0.1 0.2 1.0 0.1" ctrl="0.1 0.2 0 0"/></keyframe>'
        "</mujoco>",
    )
    conversion = plan_conversion(_spec(keyed), ConversionOptions(ee_site="tool"))
    assert conversion.home_qpos == (0.1, 0.2, 1.0, 0.1)
    assert "home posture from keyframe 'home'" in conversion.notes


def test_a_limit_given_replaces_a_missing_forcerange() -> None:
    no_force = TINY_ARM.replace(' forcerange="-40 40"', "")
    assert "has no force limit" in _refused(no_force)
    assert "--torque-limit" in _refused(no_force)
    given = ConversionOptions(
        ee_site="tool", home_qpos=HOME, torque_limit_nm=(30.0, 30.0, 25.0, 8.0)
    )
    assert plan_conversion(_spec(no_force), given).torque_limit_nm == (30.0, 30.0, 25.0, 8.0)


@pytest.mark.parametrize(
    ("xml", "options", "message"),
    [
        (
            "<mujoco><worldbody><body name='b'><geom size='0.1'/></body></worldbody></mujoco>",
            ConversionOptions(ee_body="b"),
            "the model has no joints",
        ),
        (
            TINY_ARM.replace(
                '<body name="base" pos="0 0 0.5">',
                '<body name="base" pos="0 0 0.5"><freejoint name="float"/>',
            ),
            OPTIONS,
            "joint 'float' is a free joint (a floating base)",
        ),
        (
            TINY_ARM.replace(
                '<joint name="wrist" axis="0 1 0" range="-1.5 1.5"',
                '<joint name="wrist" type="ball"',
            ),
            OPTIONS,
            "joint 'wrist' is a ball joint",
        ),
        (
            TINY_ARM.replace(
                "</mujoco>",
                '<equality><joint name="couple" joint1="elbow" joint2="wrist"/></equality>'
                "</mujoco>",
            ),
            OPTIONS,
            "equality constraint 'couple' (joint",
        ),
        (
            TINY_ARM.replace(
                "</mujoco>",
                '<tendon><fixed name="sum" range="-1 1"><joint joint="elbow" coef="1"/>'
                '<joint joint="wrist" coef="1"/></fixed></tendon></mujoco>',
            ),
            OPTIONS,
            "tendon 'sum' has limits",
        ),
        (
            TINY_ARM.replace(
                '<motor joint="wrist" ctrlrange="-8 8"/>',
                '<general joint="wrist" dyntype="filter" ctrlrange="-8 8"/>',
            ),
            OPTIONS,
            "has activation dynamics",
        ),
        (
            TINY_ARM.replace('<motor joint="wrist" ctrlrange="-8 8"/>', ""),
            OPTIONS,
            "joint 'wrist' has no actuator",
        ),
        (
            TINY_ARM.replace(
                '<motor joint="wrist" ctrlrange="-8 8"/>', '<motor joint="elbow" ctrlrange="-8 8"/>'
            ),
            OPTIONS,
            "joint 'elbow' has two actuators",
        ),
        (
            TINY_ARM,
            ConversionOptions(ee_site="nose", home_qpos=HOME),
            "no site 'nose'; sites: ['tool']",
        ),
        (TINY_ARM, ConversionOptions(ee_body="paw", home_qpos=HOME), "no body 'paw'"),
        (
            TINY_ARM,
            ConversionOptions(ee_site="tool"),
            "no keyframe: give the home posture with --home",
        ),
        (
            TINY_ARM,
            ConversionOptions(ee_site="tool", home_qpos=(0.3, 0.2, 3.0, 0.3)),
            "joint 'elbow' at 3 rad is outside its range [0, 2.5]",
        ),
        (
            TINY_ARM,
            ConversionOptions(ee_site="tool", home_qpos=(0.3, 0.2)),
            "needs 4 finite angles",
        ),
        (
            TINY_ARM,
            ConversionOptions(ee_site="tool", home_qpos=(0.0, 0.0, 0.0, 0.0)),
            "the home posture is singular",
        ),
        (
            TINY_ARM,
            ConversionOptions(ee_site="tool", home_qpos=HOME, base_body="fore"),
            "body 'fore' moves",
        ),
    ],
)
def test_each_refusal_names_its_reason(xml: str, options: ConversionOptions, message: str) -> None:
    assert message in _refused(xml, options)


def test_end_effector_must_be_one_of_body_or_site() -> None:
    with pytest.raises(ConversionError, match="exactly one of ee_body and ee_site"):
        ConversionOptions(ee_body="hand", ee_site="tool")
    with pytest.raises(ConversionError, match="exactly one of ee_body and ee_site"):
        ConversionOptions()


def test_a_joint_off_the_end_effector_chain_is_refused() -> None:
    finger = TINY_ARM.replace(
        '<site name="tool" pos="0.05 0 0"/>',
        '<site name="tool" pos="0.05 0 0"/></body><body name="finger" pos="0.1 0 0">'
        '<joint name="finger" axis="0 0 1" range="-1 1"/><geom size="0.01" mass="0.05"/>',
    ).replace(
        '<motor joint="wrist" ctrlrange="-8 8"/>',
        '<motor joint="wrist" ctrlrange="-8 8"/><motor joint="finger" ctrlrange="-1 1"/>',
    )
    message = _refused(finger, ConversionOptions(ee_site="tool", home_qpos=(*HOME, 0.0)))
    assert "joint(s) ['finger'] do not move the end effector" in message


def test_the_model_must_compile_as_given() -> None:
    assert "the model as given does not compile" in _refused(
        TINY_ARM.replace('<geom type="sphere" size="0.04" mass="0.4"/>', "")
    )


def test_a_base_away_from_the_origin_moves_the_world_and_keeps_the_physics() -> None:
    """The engine works in the world frame: an arm mounted 0.5 m up and turned 90 degrees
    (a wall mount) gets the world moved under it, gravity turned too; the gravity torques
    at home are the file's own."""
    turned = TINY_ARM.replace(
        '<body name="base" pos="0 0 0.5">', '<body name="base" pos="0.2 0 0.5" euler="0 1.5708 0">'
    )
    original = _spec(turned).compile()
    data = mujoco.MjData(original)
    data.qpos[:] = HOME
    mujoco.mj_forward(original, data)
    conversion = plan_conversion(_spec(turned), OPTIONS)
    assert conversion.base_pose_world is not None
    assert any("the world moved so that base body 'base'" in n for n in conversion.notes)
    model = apply_conversion(_spec(turned), conversion).compile()
    moved = mujoco.MjData(model)
    moved.qpos[:] = HOME
    mujoco.mj_forward(model, moved)
    base = model.body("base").id
    np.testing.assert_allclose(moved.xpos[base], 0.0, atol=1e-12)
    np.testing.assert_allclose(moved.xmat[base].reshape(3, 3), np.eye(3), atol=1e-6)
    np.testing.assert_allclose(model.opt.gravity, [9.81, 0.0, 0.0], atol=1e-4)  # turned
    np.testing.assert_allclose(moved.qfrc_bias, data.qfrc_bias, atol=1e-5)  # same physics [N m]
