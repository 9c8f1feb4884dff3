"""A robot's MuJoCo model with the eq. 7 impedance built in as actuators, and probes."""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.robots import ImpedanceGains, Robot
from server.learning.validation import FloatArray

AXES = ("x", "y", "z")


@dataclass(frozen=True, eq=False)
class ImpedancePlant:
    """``robot`` + ``gains`` (+ a point ``payload_kg`` at the end effector) as one MjModel.

    Actuators, in order: the robot's M motors (ctrl = tau_f [N m]); 3 position actuators
    on the end-effector site along the base axes (ctrl = p_d [m], force K_p e); 3 velocity
    actuators (ctrl = p_dot_d [m/s], force K_d e_dot). Their generalized force is exactly
    J^T (K_p e + K_d e_dot). For the batched engine K_n and the posture spring K_q become
    joint damping and stiffness (unprojected, see sim/__init__).
    Sensors, in order: end-effector position [m] and linear velocity [m/s] in the base frame,
    and the total actuator torque per joint [N m].
    """

    robot: Robot
    gains: ImpedanceGains
    payload_kg: float = 0.0
    #: True (batched engine): K_n as joint damping. False (online engine): the engine applies
    #: the projected -N K_n q_dot of eq. 7 itself.
    nullspace_as_joint_damping: bool = True
    model: mujoco.MjModel = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not np.isfinite(self.payload_kg) or self.payload_kg < 0.0:
            raise InvalidInputError("payload_kg", f"must be finite and >= 0, got {self.payload_kg}")
        spec = self.robot.make_spec()
        if self.payload_kg > 0.0:
            ee = spec.site(self.robot.ee_site)
            parent = ee.parent
            load = parent.add_body(name="cmpdb_payload", pos=ee.pos)
            r = 0.02  # a 2 cm sphere: inertia 2/5 m r^2, visible in the viewer
            load.add_geom(
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[r, 0, 0],
                contype=0,
                conaffinity=0,
                rgba=[0.9, 0.6, 0.1, 1],
                mass=self.payload_kg,
            )
        # Position actuators first (ctrl = p_d), then velocity actuators (ctrl = p_dot_d).
        for kind in ("kp", "kd"):
            for k, axis in enumerate(AXES):
                actuator = spec.add_actuator(
                    name=f"cmpdb_{kind}_{axis}",
                    trntype=mujoco.mjtTrn.mjTRN_SITE,
                    target=self.robot.ee_site,
                    refsite=self.robot.base_site,
                    gear=np.eye(6)[k],
                )
                if kind == "kp":
                    actuator.set_to_position(kp=self.gains.kp_n_per_m)
                else:
                    actuator.set_to_velocity(kv=self.gains.kd_ns_per_m)
        site, ref = mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_SITE
        spec.add_sensor(
            name="cmpdb_p",
            type=mujoco.mjtSensor.mjSENS_FRAMEPOS,
            objtype=site,
            objname=self.robot.ee_site,
            reftype=ref,
            refname=self.robot.base_site,
        )
        spec.add_sensor(
            name="cmpdb_v",
            type=mujoco.mjtSensor.mjSENS_FRAMELINVEL,
            objtype=site,
            objname=self.robot.ee_site,
            reftype=ref,
            refname=self.robot.base_site,
        )
        for name in self.robot.joint_names:
            spec.add_sensor(
                name=f"cmpdb_tau_{name}",
                type=mujoco.mjtSensor.mjSENS_JOINTACTFRC,
                objtype=mujoco.mjtObj.mjOBJ_JOINT,
                objname=name,
            )
        model = spec.compile()
        if self.nullspace_as_joint_damping:
            # K_n and the posture spring K_q (which holds the redundant joints of the iiwa
            # against gravity) as joint properties, unprojected.
            model.dof_damping[:] += self.gains.kn_nms_per_rad
            model.jnt_stiffness[:] += self.gains.kq_nm_per_rad
            model.qpos_spring[:] = self.robot.home_qpos
        object.__setattr__(self, "model", model)

    @property
    def n_joints(self) -> int:
        return self.robot.dof

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def ee_site_id(self) -> int:
        return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, self.robot.ee_site))

    def home_state(self) -> FloatArray:
        """Full physics state at rest in the home posture. Shape (nstate,)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.robot.home_qpos
        mujoco.mj_forward(self.model, data)
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, data, state, spec)
        return state

    def home_ee_position_m(self) -> FloatArray:
        return self.robot.home_ee_position_m()
