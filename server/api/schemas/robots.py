"""Robot descriptions (read-only; the registry in server.learning.robots owns them)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class GainsPublic(BaseModel):
    """Eq. 7 Cartesian impedance gains of one preset."""

    kp_n_per_m: float = Field(description="K_p [N/m]")
    kd_ns_per_m: float = Field(description="K_d [N s/m]")
    kn_nms_per_rad: float = Field(description="null-space damping K_n [N m s/rad]")
    ki: float = Field(description="K_i on the acceleration error [N s^2/m]")


class RobotPublic(BaseModel):
    name: str
    dof: int
    joint_names: list[str]
    home_qpos: list[float] = Field(description="[rad]")
    home_ee_position: list[float] = Field(description="end effector at home, base frame [m]")
    timestep: float = Field(description="simulation time step [s]")
    default_gains: dict[str, GainsPublic] = Field(description="gain presets by name")

    model_config = ConfigDict(
        json_schema_extra={
            "examples": [
                {
                    "name": "coman_arm",
                    "dof": 4,
                    "joint_names": ["r_shoulder_pitch", "r_shoulder_roll", "r_shoulder_yaw"],
                    "home_qpos": [0.0, 0.0, 0.0, -1.0],
                    "home_ee_position": [0.16, -0.139, -0.206],
                    "timestep": 0.001,
                    "default_gains": {
                        "low": {
                            "kp_n_per_m": 500.0,
                            "kd_ns_per_m": 40.0,
                            "kn_nms_per_rad": 1.0,
                            "ki": 0.0,
                        }
                    },
                }
            ]
        }
    )


class RobotsPublic(BaseModel):
    data: list[RobotPublic]
    count: int
