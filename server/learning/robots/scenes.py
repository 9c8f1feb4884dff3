"""Scenes: an arm of the registry plus fixed environment bodies, as a Robot of its own.

``<arm>_hammer``: the hand rigidly holds :data:`~server.learning.robots.hammer.HAMMER_16OZ`,
handle horizontal along ``handle_dir`` at the home posture, head axis vertical, face down;
the end effector is the centre of the face (site ``hammer_face``), so p, e and the DMP are
the face's. A table's top lies ``TABLE_BELOW_FACE_M`` under the face at home.
``<arm>_obstacle``: the bare arm (end effector ``ee``, as for the reaches) with a box on the
path of the first reach target (+x, 14 cm) and a collision sphere at the end effector. The box
is a person's lower arm: every contact with it is ISO/TS 15066's 40 N/mm spring for the arm's
effective mass where it touches (:mod:`~server.learning.robots.body_region`; the box has
MuJoCo's contact priority, so its solref holds whichever robot geom hits it). ``rigid`` boxes
(:func:`obstacle_scene` with ``body_region_n_per_m=None``) use ``SCENE_SOLREF`` as the table.

Collision bits: scene bodies contype 0 / conaffinity 3; the tool and the end-effector
sphere contype 2 / conaffinity 0, so they hit the scene and never the arm. coman_arm's own
geoms never collide (contype 0); iiwa14's (contype 1) hit the scene too.

Contact with the scene: ``SCENE_SOLREF`` = (2 ms, 1), the stiffest time constant MuJoCo
integrates at the arms' 1 ms step (it clamps any shorter one to 2 steps, ``refsafe``),
critically damped; ``solimp`` is MuJoCo's default (impedance 0.9-0.95 over 1 mm). The
stiffest, because a steel face on a wooden table top (a ~0.6 ms contact) is stiffer than any
1 ms step resolves: the first-step peak force is the solver's, and the protocol also reports
a 10 ms mean, which is not (``server.experiments.hammer``; docs/decisions/hammer-and-table.md).
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.robots.body_region import (
    LOWER_ARM_N_PER_M,
    SPRING_SOLIMP,
    effective_mass_kg,
    spring_solref,
)
from server.learning.robots.hammer import HAMMER_16OZ, Cylinder, Hammer
from server.learning.robots.robot import Robot
from server.learning.validation import FloatArray

TABLE_BELOW_FACE_M = 0.05
TABLE_HALF_SIZE_M = (0.15, 0.15, 0.02)
SCENE_SOLREF = (0.002, 1.0)
_DEFAULT_SOLIMP = (0.9, 0.95, 0.001, 0.5, 2.0)  # MuJoCo's default
#: The obstacle: its near face is where the end-effector sphere touches it after this much
#: of the 14 cm reach along +x (just past the min-jerk peak speed, at 7 cm).
OBSTACLE_CONTACT_AFTER_M = 0.08
OBSTACLE_HALF_SIZE_M = (0.03, 0.08, 0.08)
EE_SPHERE_RADIUS_M = 0.025
_SCENE_BITS = {"contype": 0, "conaffinity": 3}
_TOOL_BITS = {"contype": 2, "conaffinity": 0}


def _home_frame(base: Robot, site: str) -> tuple[FloatArray, FloatArray, FloatArray, str]:
    """(site position, parent body position, parent body rotation Shape (3, 3), parent
    body name) at the home posture, world frame."""
    data = base.make_data()
    site_id = base.model.site(site).id
    body = int(base.model.site_bodyid[site_id])
    return (
        np.array(data.site_xpos[site_id]),
        np.array(data.xpos[body]),
        np.array(data.xmat[body]).reshape(3, 3),
        base.model.body(body).name,
    )


def _quat_of(rot_world_to_local: FloatArray) -> list[float]:
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(rot_world_to_local).reshape(-1))
    return quat.tolist()


def _z_to(direction: FloatArray) -> FloatArray:
    """A rotation matrix whose z column is ``direction`` (unit)."""
    quat = np.zeros(4)
    mujoco.mju_quatZ2Vec(quat, np.asarray(direction, dtype=float))
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)


def _add_cylinder_body(
    parent: mujoco.MjsBody,
    name: str,
    part: Cylinder,
    pos_world: FloatArray,
    rot_world: FloatArray,
    frame: tuple[FloatArray, FloatArray],
    rgba: list[float],
) -> mujoco.MjsBody:
    """A welded child body whose z axis is the cylinder's axis, inertia stated explicitly."""
    origin, rot = frame
    body = parent.add_body(
        name=name,
        pos=(rot.T @ (pos_world - origin)).tolist(),
        quat=_quat_of(rot.T @ rot_world),
    )
    body.explicitinertial = True
    body.mass = part.mass_kg
    body.inertia = list(part.diag_inertia_kg_m2)
    body.ipos = [0.0, 0.0, 0.0]
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[part.radius_m, part.length_m / 2.0, 0.0],
        rgba=rgba,
        solref=list(SCENE_SOLREF),
        **_TOOL_BITS,
    )
    return body


def add_hammer(
    spec: mujoco.MjSpec,
    base: Robot,
    handle_dir: FloatArray,
    hammer: Hammer = HAMMER_16OZ,
    *,
    table: bool = True,
) -> None:
    """Weld ``hammer`` to the body of ``base.ee_site`` (grip at the site) and add the table
    (``table=False``: the same hammer in free space)."""
    grip, origin, rot, body_name = _home_frame(base, base.ee_site)
    handle_dir = np.asarray(handle_dir, dtype=float) / np.linalg.norm(handle_dir)
    parent = spec.body(body_name)
    frame = (origin, rot)
    handle_centre = grip + handle_dir * hammer.handle.length_m / 2.0
    _add_cylinder_body(
        parent,
        "hammer_handle",
        hammer.handle,
        handle_centre,
        _z_to(handle_dir),
        frame,
        [0.6, 0.4, 0.2, 1.0],
    )
    head_centre = grip + handle_dir * hammer.handle.length_m
    head = _add_cylinder_body(
        parent, "hammer_head", hammer.head, head_centre, np.eye(3), frame, [0.3, 0.3, 0.35, 1.0]
    )
    head.add_site(name="hammer_face", pos=[0.0, 0.0, -hammer.head.length_m / 2.0], size=[0.008])
    if not table:
        return
    face = head_centre - np.array([0.0, 0.0, hammer.head.length_m / 2.0])
    top = face[2] - TABLE_BELOW_FACE_M
    body = spec.worldbody.add_body(name="table", pos=[face[0], face[1], top - TABLE_HALF_SIZE_M[2]])
    body.add_geom(
        name="table",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(TABLE_HALF_SIZE_M),
        rgba=[0.55, 0.45, 0.35, 1.0],
        solref=list(SCENE_SOLREF),
        **_SCENE_BITS,
    )


def add_obstacle(
    spec: mujoco.MjSpec,
    base: Robot,
    direction: FloatArray,
    contact: tuple[list[float], list[float]] | None = None,
) -> None:
    """A box across the reach from home along ``direction``, and a sphere at the ee site.

    ``contact``: the box's (solref, solimp), used for every contact with it (its geom has
    MuJoCo's contact priority); None: the rigid ``SCENE_SOLREF``."""
    grip, origin, rot, body_name = _home_frame(base, base.ee_site)
    direction = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    solref, solimp = contact or (list(SCENE_SOLREF), list(_DEFAULT_SOLIMP))
    site = spec.site(base.ee_site)
    spec.body(body_name).add_geom(
        name="ee_sphere",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[EE_SPHERE_RADIUS_M, 0.0, 0.0],
        pos=list(site.pos),
        density=0.0,
        rgba=[0.9, 0.3, 0.3, 0.4],
        solref=list(SCENE_SOLREF),
        **_TOOL_BITS,
    )
    depth = OBSTACLE_CONTACT_AFTER_M + EE_SPHERE_RADIUS_M + OBSTACLE_HALF_SIZE_M[0]
    box = spec.worldbody.add_body(
        name="obstacle", pos=(grip + direction * depth).tolist(), quat=_quat_of(_x_to(direction))
    )
    box.add_geom(
        name="obstacle",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(OBSTACLE_HALF_SIZE_M),
        rgba=[0.2, 0.5, 0.8, 1.0],
        solref=solref,
        solimp=solimp,
        priority=1,
        **_SCENE_BITS,
    )
    del origin, rot


def _x_to(direction: FloatArray) -> FloatArray:
    """A rotation whose x column is ``direction`` and whose z column is as vertical as can be."""
    x = direction
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    return np.stack([x, np.cross(z, x), z], axis=1)


def hammer_scene(base: Robot, handle_dir: ArrayLike, *, table: bool = True) -> Robot:
    """``<arm>_hammer``; with ``table=False`` the hammer alone (``<arm>_hammer_in_air``)."""

    def spec() -> mujoco.MjSpec:
        s = base.make_spec()
        add_hammer(s, base, np.asarray(handle_dir, dtype=float), table=table)
        return s

    return replace(
        base,
        arm=base.arm or base.name,
        name=f"{base.name}_hammer" if table else f"{base.name}_hammer_in_air",
        ee_site="hammer_face",
        spec_factory=spec,
        environment_bodies=("table",) if table else (),
        description=(
            f"{base.description}; holds a 16 oz hammer (end effector: the centre of its face) "
            f"over a table {TABLE_BELOW_FACE_M * 100:g} cm below it"
        ),
    )


def obstacle_scene(
    base: Robot,
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0),
    *,
    body_region_n_per_m: float | None = LOWER_ARM_N_PER_M,
) -> Robot:
    """``<arm>_obstacle``: the box is a person's lower arm, ISO/TS 15066's spring of
    ``body_region_n_per_m`` (:mod:`~server.learning.robots.body_region`) for this arm where
    it touches; ``None``: a rigid box (``<arm>_obstacle_rigid``)."""
    unit = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    contact = None
    if body_region_n_per_m is not None:
        mass = contact_effective_mass_kg(base, unit)
        contact = (spring_solref(body_region_n_per_m, mass).tolist(), list(SPRING_SOLIMP))

    def spec() -> mujoco.MjSpec:
        s = base.make_spec()
        add_obstacle(s, base, unit, contact)
        return s

    what = (
        f"a person's lower arm ({body_region_n_per_m / 1e3:g} N/mm, ISO/TS 15066)"
        if body_region_n_per_m is not None
        else "a rigid box"
    )
    return replace(
        base,
        arm=base.arm or base.name,
        name=f"{base.name}_obstacle" if contact else f"{base.name}_obstacle_rigid",
        spec_factory=spec,
        environment_bodies=("obstacle",),
        description=(
            f"{base.description}; {what} on the reach along +x (the end effector touches it "
            f"after {OBSTACLE_CONTACT_AFTER_M * 100:g} of the 14 cm)"
        ),
    )


def contact_effective_mass_kg(base: Robot, direction: FloatArray) -> float:
    """The arm's effective mass along ``direction`` where its sphere first touches the box:
    the end effector ``OBSTACLE_CONTACT_AFTER_M`` out from home (position IK)."""
    from server.learning.kinematics import solve_position_ik  # kinematics imports robots

    touch = base.home_ee_position_m() + OBSTACLE_CONTACT_AFTER_M * base.vector_world_to_base(
        direction
    )
    posture = solve_position_ik(base, touch)
    return effective_mass_kg(base, posture.qpos, direction)
