"""The shipped CoMan-like 4-DOF right arm (models/coman_arm.xml; sources in its header)."""

from __future__ import annotations

from importlib import resources

import mujoco
import numpy as np

from server.learning.robots.bundle import ModelBundle
from server.learning.robots.robot import ImpedanceGains, Robot

NAME = "coman_arm"
MODEL_FILE = "coman_arm.xml"

#: ``low`` (compliant) and ``stiff`` (15x K_p) impedance presets.
# why: without a TP low misses a 14 cm reach by 12-33 mm, stiff by 1.0-3.2 mm, neither near a
# motor or joint limit (docs/decisions/gain-presets.md; tests/learning/test_robots.py)
GAINS = {
    "low": ImpedanceGains(kp_n_per_m=500.0, kd_ns_per_m=40.0, kn_nms_per_rad=1.0),
    "stiff": ImpedanceGains(kp_n_per_m=7500.0, kd_ns_per_m=170.0, kn_nms_per_rad=1.0),
}


def _spec() -> mujoco.MjSpec:
    xml = resources.files("server.learning.robots").joinpath("models", MODEL_FILE).read_text()
    return mujoco.MjSpec.from_string(xml)


def bundle() -> ModelBundle:
    """The model's bytes: the one MJCF file (its geoms are primitives, no meshes)."""
    data = resources.files("server.learning.robots").joinpath("models", MODEL_FILE).read_bytes()
    return ModelBundle(root=MODEL_FILE, files={MODEL_FILE: data})


def make_coman_arm() -> Robot:
    spec = _spec()
    model = spec.compile()
    key = model.key("home")
    joints = tuple(model.joint(j).name for j in range(model.njnt))
    return Robot(
        name=NAME,
        dof=model.nv,
        joint_names=joints,
        ee_site="ee",
        base_body="torso",
        base_site="base",
        home_qpos=np.array(key.qpos, dtype=np.float64),
        torque_limit_nm=np.array(model.actuator_ctrlrange[:, 1], dtype=np.float64),
        timestep_s=float(model.opt.timestep),
        gains=GAINS,
        spec_factory=_spec,
        bundle_factory=bundle,
        description="CoMan-like right arm: shoulder pitch, roll, yaw, elbow; fixed torso",
    )
