"""A robot's MuJoCo model (+ an optional point payload) with the eq. 7 law that drives it."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.impedance import ImpedanceLaw
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.contact import ContactSide
from server.learning.validation import FloatArray

#: Radius of the payload sphere [m]: its inertia is 2/5 m r^2, and it is visible in the viewer.
PAYLOAD_RADIUS_M = 0.02


@dataclass(frozen=True, eq=False)
class ImpedancePlant:
    """``robot`` + ``gains`` (+ a point ``payload_kg`` at the end effector) as one MjModel.

    The model's actuators are the robot's M torque motors alone: ctrl = tau_u of eq. 7 [N m].
    The controller never sees the payload (it has no dynamic model); only the physics does.
    ``contacts`` tells robot geoms from the scene's (``robot.environment_bodies``).
    """

    robot: Robot
    gains: ImpedanceGains
    payload_kg: float = 0.0
    model: mujoco.MjModel = field(init=False, repr=False)
    law: ImpedanceLaw = field(init=False, repr=False)
    contacts: ContactSide = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not np.isfinite(self.payload_kg) or self.payload_kg < 0.0:
            raise InvalidInputError("payload_kg", f"must be finite and >= 0, got {self.payload_kg}")
        spec = self.robot.make_spec()
        if self.payload_kg > 0.0:
            ee = spec.site(self.robot.ee_site)
            load = ee.parent.add_body(name="cmpdb_payload", pos=ee.pos)
            load.add_geom(
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[PAYLOAD_RADIUS_M, 0, 0],
                contype=0,
                conaffinity=0,
                rgba=[0.9, 0.6, 0.1, 1],
                mass=self.payload_kg,
            )
        model = spec.compile()
        if model.nu != self.robot.dof or model.nv != self.robot.dof:
            raise InvalidInputError("robot", f"{self.robot.name}: expects one motor per joint")
        object.__setattr__(self, "model", model)
        law = ImpedanceLaw(self.gains, self.robot.home_qpos[: model.nv], self.robot.torque_limit_nm)
        object.__setattr__(self, "law", law)
        object.__setattr__(self, "contacts", ContactSide(model, self.robot.environment_bodies))

    @property
    def n_joints(self) -> int:
        return self.robot.dof

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def ee_site_id(self) -> int:
        return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.robot.ee_site))

    @property
    def ee_body_id(self) -> int:
        return int(self.model.site_bodyid[self.ee_site_id])

    def home_ee_position_m(self) -> FloatArray:
        return self.robot.home_ee_position_m()
