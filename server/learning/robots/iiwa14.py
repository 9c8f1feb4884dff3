"""KUKA LBR iiwa 14 from MuJoCo Menagerie, with an ``ee`` site at the flange.

The menagerie file stays untouched on disk; every edit is made on the parsed MjSpec: an ``ee``
site at the flange (the menagerie ``attachment`` frame), a ``base`` site, armature on every
joint, a 1 ms timestep (as coman_arm, for the explicit per-step impedance) and the ``home``
keyframe set to HOME_QPOS.
"""

from __future__ import annotations

import mujoco
import numpy as np

from server.learning.errors import ModelUnavailableError
from server.learning.robots.bundle import ModelBundle
from server.learning.robots.robot import ImpedanceGains, Robot

NAME = "iiwa14"
MENAGERIE_ROBOT = "kuka_iiwa_14"
MENAGERIE_ENTRY = "iiwa14"
TIMESTEP_S = 0.001
#: Reflected rotor inertia [kg m^2], assumed (the menagerie model has none).
# why: without it link 7 makes joint damping above ~2 N m s/rad unstable at 1 ms
# (docs/decisions/iiwa14-armature.md)
ARMATURE_KG_M2 = 0.1
#: Elbow bent, wrist bent, away from the singular stretched posture and from joint limits.
HOME_QPOS = np.array([0.0, 0.6, 0.0, -1.4, 0.0, 1.0, 0.0])

#: ``low`` (compliant) and ``stiff`` (15x K_p) impedance presets, with a posture spring K_q.
# why: low misses a reach by ~28 mm, stiff by ~2 mm (docs/decisions/gain-presets.md); without K_q
# gravity drives the 4 self-motion DOF into a limit (docs/decisions/iiwa14-posture-spring.md)
GAINS = {
    "low": ImpedanceGains(
        kp_n_per_m=3000.0, kd_ns_per_m=300.0, kn_nms_per_rad=10.0, kq_nm_per_rad=50.0
    ),
    "stiff": ImpedanceGains(
        kp_n_per_m=45000.0, kd_ns_per_m=1200.0, kn_nms_per_rad=10.0, kq_nm_per_rad=50.0
    ),
}

HOW_TO_GET = (
    "the iiwa14 model comes from the mujoco-menagerie package: either let it download "
    f"'{MENAGERIE_ROBOT}' into its cache (needs internet; `python -m mujoco_menagerie prefetch "
    f"{MENAGERIE_ROBOT}` or "
    f"mujoco_menagerie.prefetch(['{MENAGERIE_ROBOT}'])), or set MENAGERIE_ROOT to a folder that "
    f"holds {MENAGERIE_ROBOT}/ (tests use MENAGERIE_ROOT=../shared/menagerie)"
)


def _spec() -> mujoco.MjSpec:
    try:
        import mujoco_menagerie

        spec = mujoco_menagerie.get(MENAGERIE_ROBOT).spec(MENAGERIE_ENTRY)
    except Exception as exc:  # MenagerieError, OSError, mujoco parse errors: all mean "absent"
        raise ModelUnavailableError(f"cannot load {NAME}: {exc}; {HOW_TO_GET}") from exc
    spec.option.timestep = TIMESTEP_S
    for joint in spec.joints:
        joint.armature = ARMATURE_KG_M2
    spec.body("attachment").add_site(name="ee", pos=[0.0, 0.0, 0.0], size=[0.01, 0.01, 0.01])
    spec.body("base").add_site(name="base", pos=[0.0, 0.0, 0.0], size=[0.01, 0.01, 0.01])
    spec.key("home").qpos = HOME_QPOS.tolist()
    return spec


def bundle() -> ModelBundle:
    """The menagerie files the model is made of (iiwa14.xml and its meshes), as stored."""
    try:
        import mujoco_menagerie

        path = mujoco_menagerie.get(MENAGERIE_ROBOT).xml(MENAGERIE_ENTRY)
    except Exception as exc:  # as in _spec: the model is absent
        raise ModelUnavailableError(f"cannot load {NAME}: {exc}; {HOW_TO_GET}") from exc
    return ModelBundle.from_file(path)


def make_iiwa14() -> Robot:
    spec = _spec()
    try:
        model = spec.compile()
    except ValueError as exc:  # missing meshes surface only at compile time
        raise ModelUnavailableError(f"cannot compile {NAME}: {exc}; {HOW_TO_GET}") from exc
    joints = tuple(model.joint(j).name for j in range(model.njnt))
    return Robot(
        name=NAME,
        dof=model.nv,
        joint_names=joints,
        ee_site="ee",
        base_body="base",
        base_site="base",
        home_qpos=HOME_QPOS.copy(),
        torque_limit_nm=np.array(model.actuator_ctrlrange[:, 1], dtype=np.float64),
        timestep_s=float(model.opt.timestep),
        gains=GAINS,
        spec_factory=_spec,
        bundle_factory=bundle,
        description="KUKA LBR iiwa 14 (MuJoCo Menagerie), 7 torque motors",
    )
