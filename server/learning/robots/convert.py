"""A user's MJCF made ready for the 1 kHz eq. 7 loop, or refused with the reason.

:func:`plan_conversion` reads the model as given (compiled once) and decides; the
:class:`Conversion` it returns is plain data (stored with the robot), and
:func:`apply_conversion` makes exactly those edits on any fresh spec of the same file.

The rules (each refusal raises :class:`ConversionError` naming what is wrong):

- Joints: at least one, every one a hinge on the end effector's chain. A free joint (a
  floating base), ball or slide joints, and joints that do not move the end effector are
  refused: eq. 7 drives one revolute joint per motor through the site's Jacobian.
- Motors: one torque motor per joint, ``ctrl`` = tau [N m], gear 1, replacing whatever the
  file has. A ``motor`` keeps its limit, gear x ctrlrange (or its forcerange); a
  ``position`` or ``velocity`` servo becomes a motor limited by the servo's forcerange (its
  kp and kv are dropped: the stiffness is eq. 7's). Without a limit in the file,
  ``torque_limit_nm`` must give one, else refused. Asymmetric ranges keep the smaller side
  (eq. 7 saturates symmetrically). Actuators with activation dynamics, muscles, actuators
  on tendons or sites, and two actuators on one joint are refused.
- Constraints: equality constraints (weld, connect, joint or tendon couplings) and tendons
  with limits are refused: eq. 7 commands every joint independently and cannot know of a
  constraint between them. Passive tendons (springs, damping) are plant dynamics, kept.
- Timestep: the control period, 1 ms, with MuJoCo's ``implicitfast`` integrator (both
  built-in arms and Menagerie's), so the model's own joint damping is integrated implicitly.
- Home: ``home_qpos``, else the keyframe ``home``, else the file's first keyframe, else
  refused. It must lie inside every limited joint's range, touch nothing and be
  non-singular (the rule's Lambda = (J M^-1 J^T)^-1 needs J of full rank). Every other
  keyframe is dropped (its ``ctrl`` meant the old actuators).
- Sites: ``ee_site`` as given, or ``cmpdb_ee`` at the origin of ``ee_body``; ``cmpdb_base``
  at the base body, by default the fixed body the arm's first joint hangs from.
- Base frame: the engine works in the world frame, so a base body away from the world's
  origin (an arm on a table, a wall mount) moves the whole world with it: everything in
  the worldbody goes into one frame that puts the base at the origin, unrotated, and gravity
  turns with it. The physics is the same; positions in the API are in the base frame.
- Self-collisions: MuJoCo's parent filter skips a pair whose parent is welded to the world
  (Menagerie's Panda: link0 and link1), so every parent/child pair of the arm is excluded.
  Contacts between non-adjacent links stay as the file has them.
- Armature: joints with none get the floor of :mod:`~server.learning.robots.gain_rule`
  (set later, with the gains: :func:`~server.learning.robots.gain_rule.armature_floor`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import Any

import mujoco
import numpy as np

from server.learning.errors import InvalidInputError

TIMESTEP_S = 0.001
EE_SITE = "cmpdb_ee"
BASE_SITE = "cmpdb_base"
MOTOR_PREFIX = "cmpdb_"
#: J's smallest singular value at home below this [m/rad] is a singular home posture.
MIN_SINGULAR_M = 1e-3
_LIMIT_TOL_RAD = 1e-9
_TRN_JOINT = int(mujoco.mjtTrn.mjTRN_JOINT)
_TRN_JOINT_IN_PARENT = int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)


class ConversionError(InvalidInputError):
    """The model cannot be made into an eq. 7 robot; ``field`` names the input at fault."""


@dataclass(frozen=True)
class ConversionOptions:
    """What a registration names: the end effector (a body or a site), optionally the base
    body, the home posture [rad] and motor limits [N m] (one per joint, or one for all)."""

    ee_body: str | None = None
    ee_site: str | None = None
    base_body: str | None = None
    home_qpos: tuple[float, ...] | None = None
    torque_limit_nm: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if (self.ee_body is None) == (self.ee_site is None):
            raise ConversionError("ee", "give exactly one of ee_body and ee_site")


@dataclass(frozen=True)
class Conversion:
    """The edits that make the file an eq. 7 robot (JSON-able: :meth:`to_dict`)."""

    joint_names: tuple[str, ...]
    torque_limit_nm: tuple[float, ...]
    home_qpos: tuple[float, ...]
    ee_site: str
    base_body: str
    #: The body ``cmpdb_ee`` is added to; None when ``ee_site`` is the file's own site.
    ee_body: str | None = None
    #: Armature per joint [kg m^2] once the floor is applied (None: as the file has it).
    armature_kg_m2: tuple[float, ...] | None = None
    excluded_pairs: tuple[tuple[str, str], ...] = ()
    #: The base body's pose in the file's world, (x, y, z, qw, qx, qy, qz) [m]; None: at the
    #: origin, unrotated (the world is moved so that it is).
    base_pose_world: tuple[float, ...] | None = None
    #: What was changed and why, one line each (shown at registration).
    notes: tuple[str, ...] = field(default=(), compare=False)

    @property
    def dof(self) -> int:
        return len(self.joint_names)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Conversion:
        armature = data.get("armature_kg_m2")
        return cls(
            joint_names=tuple(data["joint_names"]),
            torque_limit_nm=tuple(float(v) for v in data["torque_limit_nm"]),
            home_qpos=tuple(float(v) for v in data["home_qpos"]),
            ee_site=str(data["ee_site"]),
            base_body=str(data["base_body"]),
            ee_body=data.get("ee_body"),
            armature_kg_m2=None if armature is None else tuple(float(v) for v in armature),
            excluded_pairs=tuple((str(a), str(b)) for a, b in data.get("excluded_pairs", ())),
            base_pose_world=None
            if data.get("base_pose_world") is None
            else tuple(float(v) for v in data["base_pose_world"]),
            notes=tuple(data.get("notes", ())),
        )


def plan_conversion(spec: mujoco.MjSpec, options: ConversionOptions) -> Conversion:
    """Check the model of ``spec`` (left unedited) and decide its conversion."""
    model = _compile(spec.copy(), "the model as given")
    notes: list[str] = []
    joints = _check_joints(model)
    _check_constraints(model, notes)
    ee_site, ee_body, ee_body_id = _end_effector(model, options)
    _check_chain(model, ee_body_id, joints)
    base_body = _base_body(model, options.base_body, joints, ee_body_id)
    limits = _motor_limits(model, options.torque_limit_nm, notes)
    home = _home(model, options.home_qpos, notes)
    names = tuple(model.joint(j).name for j in joints)
    base_pose = _base_pose(model, base_body)
    if base_pose is not None:
        notes.append(
            f"the world moved so that base body {base_body!r} is its origin, unrotated "
            "(the engine's base frame is the world's); gravity turned with it"
        )
    conversion = Conversion(
        joint_names=names,
        torque_limit_nm=tuple(limits),
        home_qpos=tuple(float(q) for q in home),
        ee_site=ee_site,
        base_body=base_body,
        ee_body=ee_body,
        excluded_pairs=_adjacent_pairs(model),
        base_pose_world=base_pose,
    )
    converted = _compile(apply_conversion(spec.copy(), conversion), "the converted model")
    _check_home_state(converted, conversion)
    if model.opt.timestep != TIMESTEP_S:
        notes.append(f"timestep {model.opt.timestep * 1e3:g} ms -> {TIMESTEP_S * 1e3:g} ms")
    return replace(conversion, notes=tuple(notes))


def apply_conversion(spec: mujoco.MjSpec, conversion: Conversion) -> mujoco.MjSpec:
    """Make the edits of ``conversion`` on ``spec`` (returned, edited in place)."""
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    if conversion.base_pose_world is not None:
        _move_world(spec, conversion.base_pose_world)
    for actuator in list(spec.actuators):
        spec.delete(actuator)
    for name, limit in zip(conversion.joint_names, conversion.torque_limit_nm, strict=True):
        spec.add_actuator(
            name=f"{MOTOR_PREFIX}{name}",
            target=name,
            trntype=mujoco.mjtTrn.mjTRN_JOINT,
            dyntype=mujoco.mjtDyn.mjDYN_NONE,
            gaintype=mujoco.mjtGain.mjGAIN_FIXED,
            gainprm=[1.0] + [0.0] * 9,
            biastype=mujoco.mjtBias.mjBIAS_NONE,
            biasprm=[0.0] * 10,
            gear=[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            ctrllimited=mujoco.mjtLimited.mjLIMITED_TRUE,
            ctrlrange=[-limit, limit],
            forcelimited=mujoco.mjtLimited.mjLIMITED_FALSE,
        )
    if conversion.armature_kg_m2 is not None:
        for name, armature in zip(conversion.joint_names, conversion.armature_kg_m2, strict=True):
            spec.joint(name).armature = armature
    if conversion.ee_body is not None:
        spec.body(conversion.ee_body).add_site(name=EE_SITE, size=[0.01, 0.01, 0.01], group=4)
    spec.body(conversion.base_body).add_site(name=BASE_SITE, size=[0.01, 0.01, 0.01], group=4)
    for a, b in conversion.excluded_pairs:
        spec.add_exclude(bodyname1=a, bodyname2=b)
    for key in list(spec.keys):
        spec.delete(key)
    home = list(conversion.home_qpos)
    spec.add_key(name="home", qpos=home, qvel=[0.0] * len(home), ctrl=[0.0] * len(home))
    return spec


def _base_pose(model: mujoco.MjModel, base_body: str) -> tuple[float, ...] | None:
    """(pos, quat) of the fixed base body in the world; None at the origin, unrotated."""
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body = model.body(base_body).id
    pos, quat = np.array(data.xpos[body]), np.array(data.xquat[body])
    if np.allclose(pos, 0.0, atol=1e-12) and np.allclose(np.abs(quat[0]), 1.0, atol=1e-12):
        return None
    return tuple(float(v) for v in (*pos, *quat))


def _move_world(spec: mujoco.MjSpec, base_pose: tuple[float, ...]) -> None:
    """Put every element of the worldbody into a frame that maps the base to the origin."""
    pos, quat = np.asarray(base_pose[:3]), np.asarray(base_pose[3:])
    inverse = np.zeros(4)
    mujoco.mju_negQuat(inverse, quat)
    shifted = np.zeros(3)
    mujoco.mju_rotVecQuat(shifted, -pos, inverse)
    world = spec.worldbody
    frame = world.add_frame(pos=shifted.tolist(), quat=inverse.tolist())
    for kind in ("bodies", "geoms", "sites", "cameras", "lights", "frames"):
        for element in list(getattr(world, kind)):
            if element is not frame and element.frame is None:
                element.set_frame(frame)
    gravity = np.zeros(3)
    mujoco.mju_rotVecQuat(gravity, np.asarray(spec.option.gravity), inverse)
    spec.option.gravity = gravity.tolist()


# -- the checks ---------------------------------------------------------------------------
def _compile(spec: mujoco.MjSpec, what: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as exc:
        text = str(exc).strip().splitlines()
        raise ConversionError(
            "model", f"{what} does not compile: {text[0] if text else exc}"
        ) from None


def _name(model: mujoco.MjModel, kind: str, index: int) -> str:
    name = getattr(model, kind)(index).name
    return f"{name!r}" if name else f"#{index}"


def _check_joints(model: mujoco.MjModel) -> list[int]:
    if model.njnt == 0:
        raise ConversionError("model", "the model has no joints: there is nothing to control")
    kinds = {
        int(mujoco.mjtJoint.mjJNT_FREE): "a free joint (a floating base)",
        int(mujoco.mjtJoint.mjJNT_BALL): "a ball joint",
        int(mujoco.mjtJoint.mjJNT_SLIDE): "a slide joint",
    }
    for j in range(model.njnt):
        if not model.joint(j).name:
            raise ConversionError("model", f"joint #{j} has no name: name every joint")
        kind = kinds.get(int(model.jnt_type[j]))
        if kind is not None:
            advice = (
                "fix the arm's base to the world (remove the freejoint)"
                if int(model.jnt_type[j]) == int(mujoco.mjtJoint.mjJNT_FREE)
                else "only hinge (revolute) joints are supported"
            )
            raise ConversionError("model", f"joint {_name(model, 'joint', j)} is {kind}: {advice}")
    return list(range(model.njnt))


def _check_constraints(model: mujoco.MjModel, notes: list[str]) -> None:
    if model.neq:
        kind = mujoco.mjtEq(int(model.eq_type[0])).name.removeprefix("mjEQ_").lower()
        raise ConversionError(
            "model",
            f"equality constraint {_name(model, 'equality', 0)} ({kind}; {model.neq} in all): "
            "eq. 7 commands every joint independently and cannot handle constraints "
            "between them; remove them",
        )
    for t in range(model.ntendon):
        if model.tendon_limited[t]:
            raise ConversionError(
                "model",
                f"tendon {_name(model, 'tendon', t)} has limits: a constraint between joints "
                "that eq. 7 cannot handle; remove its range",
            )
    if model.ntendon:
        notes.append(f"{model.ntendon} passive tendon(s) kept as plant dynamics")


def _end_effector(model: mujoco.MjModel, options: ConversionOptions) -> tuple[str, str | None, int]:
    """(site name, body to add the site to or None, body id of the end effector)."""
    if options.ee_site is not None:
        site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, options.ee_site)
        if site < 0:
            known = [model.site(i).name for i in range(model.nsite) if model.site(i).name]
            raise ConversionError("ee_site", f"no site {options.ee_site!r}; sites: {known}")
        return options.ee_site, None, int(model.site_bodyid[site])
    assert options.ee_body is not None
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, options.ee_body)
    if body <= 0:
        known = [model.body(i).name for i in range(1, model.nbody) if model.body(i).name]
        raise ConversionError("ee_body", f"no body {options.ee_body!r}; bodies: {known}")
    return EE_SITE, options.ee_body, body


def _path_to_world(model: mujoco.MjModel, body: int) -> list[int]:
    path = []
    while body > 0:
        path.append(body)
        body = int(model.body_parentid[body])
    return path


def _check_chain(model: mujoco.MjModel, ee_body: int, joints: list[int]) -> None:
    chain = set(_path_to_world(model, ee_body))
    off = [model.joint(j).name for j in joints if int(model.jnt_bodyid[j]) not in chain]
    if off:
        raise ConversionError(
            "model",
            f"joint(s) {off} do not move the end effector: the controller would only damp "
            "them (a gripper or a second arm? register the arm alone)",
        )
    if not any(int(model.jnt_bodyid[j]) in chain for j in joints):
        raise ConversionError("ee", "no joint moves the end effector")


def _base_body(model: mujoco.MjModel, name: str | None, joints: list[int], ee_body: int) -> str:
    """The fixed body the arm hangs from (positions in the API are in its frame)."""
    path = _path_to_world(model, ee_body)
    if name is None:
        moving = {int(model.jnt_bodyid[j]) for j in joints}
        top = max(i for i, b in enumerate(path) if b in moving)  # the first jointed body
        parent = int(model.body_parentid[path[top]])
        if parent == 0:
            raise ConversionError(
                "base_body", "the first joint's body hangs from the world: give --base-body"
            )
        return str(model.body(parent).name)
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
    if body <= 0:
        raise ConversionError("base_body", f"no body {name!r}")
    if any(model.body_jntnum[b] for b in _path_to_world(model, body)):
        raise ConversionError("base_body", f"body {name!r} moves: the base must be fixed")
    return name


def _motor_limits(
    model: mujoco.MjModel, given: tuple[float, ...] | None, notes: list[str]
) -> list[float]:
    """One torque limit per joint [N m], from the file's actuators or ``given``."""
    if given is not None and (
        len(given) not in (1, model.njnt) or not all(np.isfinite(g) and g > 0 for g in given)
    ):
        raise ConversionError(
            "torque_limit_nm", f"give one limit > 0 or {model.njnt} (one per joint)"
        )
    from_user = None if given is None else list(given) * (model.njnt if len(given) == 1 else 1)
    limits: list[float | None] = [None] * model.njnt
    for a in range(model.nu):
        joint, limit, note = _actuator_limit(model, a)
        if limits[joint] is not None:
            raise ConversionError(
                "model", f"joint {_name(model, 'joint', joint)} has two actuators; keep one"
            )
        if limit is None and from_user is not None:
            limit, note = from_user[joint], f"{note}, limit {from_user[joint]:g} N m given"
        if limit is None:
            raise ConversionError(
                "torque_limit_nm",
                f"actuator {_name(model, 'actuator', a)} ({note}) has no force limit "
                "(forcerange or ctrlrange): give one with --torque-limit",
            )
        limits[joint] = limit
        notes.append(note)
    for j, limit in enumerate(limits):
        if limit is None:
            if from_user is None:
                raise ConversionError(
                    "torque_limit_nm",
                    f"joint {_name(model, 'joint', j)} has no actuator: give a motor limit "
                    "with --torque-limit to add one",
                )
            limits[j] = from_user[j]
            notes.append(f"joint {_name(model, 'joint', j)}: motor added, {from_user[j]:g} N m")
    return [float(limit) for limit in limits if limit is not None]


def _actuator_limit(model: mujoco.MjModel, a: int) -> tuple[int, float | None, str]:
    """(joint, limit [N m] or None, what it was) of actuator ``a``; unsupported ones refused."""
    name = _name(model, "actuator", a)
    if int(model.actuator_trntype[a]) not in (_TRN_JOINT, _TRN_JOINT_IN_PARENT):
        raise ConversionError(
            "model", f"actuator {name} drives a tendon, site or body: one motor per joint is needed"
        )
    if int(model.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE):
        raise ConversionError(
            "model",
            f"actuator {name} has activation dynamics (a muscle, filter or integrator): "
            "only motors and position or velocity servos are converted",
        )
    joint = int(model.actuator_trnid[a, 0])
    gain, bias = model.actuator_gainprm[a], model.actuator_biasprm[a]
    force = _symmetric(model.actuator_forcerange[a]) if model.actuator_forcelimited[a] else None
    gear = abs(float(model.actuator_gear[a, 0]))
    fixed = int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
    affine = int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_AFFINE)
    on = f"on joint {_name(model, 'joint', joint)}"
    if fixed and int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_NONE):
        ctrl = _symmetric(model.actuator_ctrlrange[a]) if model.actuator_ctrllimited[a] else None
        limits = [v for v in (None if ctrl is None else gear * gain[0] * ctrl, force) if v]
        return joint, min(limits) if limits else None, f"motor {name} {on}"
    if fixed and affine and bias[1] < 0.0 and np.isclose(bias[1], -gain[0]):
        return joint, force, f"position servo {name} {on} -> motor (forcerange)"
    if fixed and affine and bias[1] == 0.0 and bias[2] < 0.0:
        return joint, force, f"velocity servo {name} {on} -> motor (forcerange)"
    raise ConversionError(
        "model",
        f"actuator {name} is neither a motor nor a position or velocity servo: not converted",
    )


def _symmetric(lo_hi: np.ndarray) -> float:
    return float(min(abs(lo_hi[0]), abs(lo_hi[1])))


def _home(model: mujoco.MjModel, given: tuple[float, ...] | None, notes: list[str]) -> np.ndarray:
    names = [model.joint(j).name for j in range(model.njnt)]
    if given is not None:
        home = np.asarray(given, dtype=float)
        if home.shape != (model.nq,) or not np.all(np.isfinite(home)):
            raise ConversionError(
                "home_qpos", f"needs {model.nq} finite angles [rad], one per joint {names}"
            )
    elif model.nkey:
        key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home")
        key = max(key, 0)
        home = np.array(model.key_qpos[key], dtype=float)
        notes.append(f"home posture from keyframe {_name(model, 'key', key)}")
    else:
        raise ConversionError(
            "home_qpos",
            f"the model has no keyframe: give the home posture with --home (one angle per "
            f"joint {names}, in radians)",
        )
    for j in range(model.njnt):
        lo, hi = model.jnt_range[j]
        if model.jnt_limited[j] and not lo - _LIMIT_TOL_RAD <= home[j] <= hi + _LIMIT_TOL_RAD:
            raise ConversionError(
                "home_qpos",
                f"joint {names[j]!r} at {home[j]:g} rad is outside its range [{lo:g}, {hi:g}]",
            )
    return home


def _adjacent_pairs(model: mujoco.MjModel) -> tuple[tuple[str, str], ...]:
    """Every (parent, child) pair of bodies of the arm, both with geoms and names."""
    pairs = []
    for child in range(1, model.nbody):
        parent = int(model.body_parentid[child])
        names = model.body(parent).name, model.body(child).name
        if parent > 0 and all(names) and model.body_geomnum[parent] and model.body_geomnum[child]:
            pairs.append((str(names[0]), str(names[1])))
    return tuple(pairs)


def _check_home_state(model: mujoco.MjModel, conversion: Conversion) -> None:
    data = mujoco.MjData(model)
    data.qpos[:] = conversion.home_qpos
    mujoco.mj_forward(model, data)
    if data.ncon:
        contact = data.contact[0]
        bodies = [
            model.body(int(model.geom_bodyid[g])).name for g in (contact.geom1, contact.geom2)
        ]
        raise ConversionError(
            "home_qpos", f"at the home posture bodies {bodies[0]!r} and {bodies[1]!r} touch"
        )
    jac = np.zeros((3, model.nv))
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, conversion.ee_site)
    mujoco.mj_jacSite(model, data, jac, None, site)
    smallest = float(np.linalg.svd(jac, compute_uv=False)[-1])
    if smallest < MIN_SINGULAR_M:
        raise ConversionError(
            "home_qpos",
            f"the home posture is singular for the end effector (J's smallest singular value "
            f"{smallest:.2g} m/rad): bend the arm",
        )
