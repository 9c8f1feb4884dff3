"""A robot of the registry: its MuJoCo model, end-effector site, home posture and gain presets."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import cached_property

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.robots.bundle import ModelBundle
from server.learning.validation import FloatArray, finite, finite_array, positive


@dataclass(frozen=True)
class ImpedanceGains:
    """Gains of the eq. 7 Cartesian impedance (isotropic 3-D position task).

    ``kp_n_per_m`` K_p [N/m], ``kd_ns_per_m`` K_d [N s/m], ``kn_nms_per_rad`` null-space joint
    damping K_n [N m s/rad] (applied as -N K_n q_dot), ``ki`` K_i on the acceleration error
    [N s^2/m] (eq. 7; 0 by default, as the paper does not give it), ``kq_nm_per_rad``
    null-space posture stiffness toward the execution's start posture (home unless it starts
    elsewhere) [N m/rad] (our addition, 0 by default:
    a 7-DOF arm under a 3-D position task has 4 self-motion DOF that gravity pulls into the
    joint limits within 2 s; damping alone only slows them down).
    """

    kp_n_per_m: float
    kd_ns_per_m: float
    kn_nms_per_rad: float
    ki: float = 0.0
    kq_nm_per_rad: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "kp_n_per_m", positive("gains.kp_n_per_m", self.kp_n_per_m))
        for name in ("kd_ns_per_m", "kn_nms_per_rad", "ki", "kq_nm_per_rad"):
            value = finite(f"gains.{name}", getattr(self, name))
            if value < 0.0:
                raise InvalidInputError(f"gains.{name}", f"must be >= 0, got {value!r}")
            object.__setattr__(self, name, value)

    def scaled(self, factor: float) -> ImpedanceGains:
        """K_p and K_d times ``factor`` (K_d keeps the damping ratio only if scaled by sqrt)."""
        factor = positive("factor", factor)
        return replace(
            self, kp_n_per_m=self.kp_n_per_m * factor, kd_ns_per_m=self.kd_ns_per_m * factor
        )


@dataclass(frozen=True, eq=False)
class Robot:
    """One registry entry. Positions in the API are in the frame of ``base_body``.

    ``home_qpos`` Shape (nq,) [rad]; ``torque_limit_nm`` Shape (M,) [N m], the motors'
    ctrlrange; ``spec_factory`` builds a fresh, editable :class:`mujoco.MjSpec` (sites ``ee_site``
    and ``base_site`` present, keyframe ``home`` = ``home_qpos``, ``timestep_s`` set).
    For both shipped robots the base body is fixed to the world at the origin, unrotated, so
    base frame == world frame; :meth:`world_to_base` converts in general.
    ``environment_bodies``: the fixed bodies of a scene (table, obstacle) whose contacts with
    the robot's moving bodies the engine measures; empty for a bare arm.
    """

    name: str
    dof: int
    joint_names: tuple[str, ...]
    ee_site: str
    base_body: str
    base_site: str
    home_qpos: FloatArray
    torque_limit_nm: FloatArray
    timestep_s: float
    gains: Mapping[str, ImpedanceGains]
    spec_factory: Callable[[], mujoco.MjSpec] = field(repr=False)
    description: str = ""
    environment_bodies: tuple[str, ...] = ()
    #: The registry arm a scene is built on ("" for an arm itself): per-arm settings, such
    #: as the learning rate, follow it.
    arm: str = ""
    #: "built-in" (a module of this package), "mjcf" or "menagerie" (registered by a user).
    source: str = "built-in"
    #: The model's bytes (``bundle.ModelBundle``) on demand; its sha256 is ``model_sha256``.
    bundle_factory: Callable[[], ModelBundle] | None = field(default=None, repr=False)
    #: eq. 13's r = alpha_t / K_p per learning preset; empty: ``params.LEARNING_RATE``'s.
    learning_rate: Mapping[str, float] = field(default_factory=dict)
    #: What registration changed in a user's model, one line each (``convert.py``).
    conversion_notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "home_qpos", finite_array("home_qpos", self.home_qpos, (None,)))
        object.__setattr__(
            self,
            "torque_limit_nm",
            finite_array("torque_limit_nm", self.torque_limit_nm, (self.dof,)),
        )
        if "low" not in self.gains or "stiff" not in self.gains:
            raise InvalidInputError("gains", "needs at least the 'low' and 'stiff' presets")

    @cached_property
    def model_sha256(self) -> str:
        """The sha256 of the model's files (MJCF + assets); "" when it has no bundle."""
        return "" if self.bundle_factory is None else self.bundle_factory().sha256

    def make_spec(self) -> mujoco.MjSpec:
        """A fresh editable spec on every call; edit it freely (site actuators, payloads)."""
        return self.spec_factory()

    @cached_property
    def model(self) -> mujoco.MjModel:
        """The compiled model, compiled once. Treat it as read-only (shared by every caller)."""
        model = self.make_spec().compile()
        if model.nv != self.dof or model.nu != self.dof or model.nq != self.home_qpos.size:
            raise InvalidInputError(
                "robot", f"{self.name}: model has nq={model.nq} nv={model.nv} nu={model.nu}"
            )
        return model

    @cached_property
    def ee_site_id(self) -> int:
        return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.ee_site))

    @cached_property
    def base_pose(self) -> tuple[FloatArray, FloatArray]:
        """(position Shape (3,) [m], rotation Shape (3, 3)) of the base body in the world."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.home_qpos
        mujoco.mj_kinematics(self.model, data)
        body = data.body(self.base_body)
        pos = np.array(body.xpos, dtype=np.float64)
        rot = np.array(body.xmat, dtype=np.float64).reshape(3, 3)
        pos.setflags(write=False)
        rot.setflags(write=False)
        return pos, rot

    def world_to_base(self, p_world_m: ArrayLike) -> FloatArray:
        """Point(s) Shape (..., 3) [m] from the world frame into the base frame."""
        pos, rot = self.base_pose
        return np.asarray((np.asarray(p_world_m, dtype=np.float64) - pos) @ rot)

    def base_to_world(self, p_base_m: ArrayLike) -> FloatArray:
        """Point(s) Shape (..., 3) [m] from the base frame into the world frame."""
        pos, rot = self.base_pose
        return np.asarray(np.asarray(p_base_m, dtype=np.float64) @ rot.T + pos)

    def vector_world_to_base(self, v_world: ArrayLike) -> FloatArray:
        """Free vector(s) Shape (..., 3) (velocity, force) from world into base orientation."""
        return np.asarray(np.asarray(v_world, dtype=np.float64) @ self.base_pose[1])

    def make_data(self, model: mujoco.MjModel | None = None) -> mujoco.MjData:
        """MjData at ``home_qpos`` with zero velocity, forward dynamics evaluated."""
        model = self.model if model is None else model
        data = mujoco.MjData(model)
        data.qpos[: self.home_qpos.size] = self.home_qpos
        mujoco.mj_forward(model, data)
        return data

    def ee_position_m(self, qpos: ArrayLike) -> FloatArray:
        """End-effector site position in the base frame at ``qpos`` Shape (nq,). Shape (3,) [m]."""
        q = finite_array("qpos", qpos, (self.model.nq,))
        data = mujoco.MjData(self.model)
        data.qpos[:] = q
        mujoco.mj_kinematics(self.model, data)
        return self.world_to_base(data.site_xpos[self.ee_site_id])

    def home_ee_position_m(self) -> FloatArray:
        """End-effector position at ``home_qpos``, base frame. Shape (3,) [m]."""
        return self.ee_position_m(self.home_qpos)

    def clip_torque(self, tau_nm: ArrayLike) -> FloatArray:
        """``tau_nm`` Shape (M,) clipped to +-``torque_limit_nm`` (what the motors can apply)."""
        return np.clip(
            np.asarray(tau_nm, dtype=np.float64), -self.torque_limit_nm, self.torque_limit_nm
        )

    def is_saturated(self, tau_nm: ArrayLike) -> bool:
        """Whether any joint of ``tau_nm`` Shape (M,) exceeds its torque limit."""
        return bool(np.any(np.abs(np.asarray(tau_nm)) > self.torque_limit_nm))
