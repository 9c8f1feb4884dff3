"""Robot descriptions, and the registration of a robot (POST /robots, admin).

The built-in arms come from server.learning.robots; registered ones from the database
(their model's bytes, hash and definition: server/services/robots.py).
"""

from __future__ import annotations

from typing import Any

from pydantic import Base64Bytes, BaseModel, ConfigDict, Field

from db.vocabulary import RobotSourceName
from server.api.schemas.common import STRICT_INPUT


class GainsPublic(BaseModel):
    """Eq. 7 Cartesian impedance gains of one preset."""

    kp_n_per_m: float = Field(description="K_p [N/m]")
    kd_ns_per_m: float = Field(description="K_d [N s/m]")
    kn_nms_per_rad: float = Field(description="null-space damping K_n [N m s/rad]")
    ki: float = Field(description="K_i on the acceleration error [N s^2/m]")
    kq_nm_per_rad: float = Field(
        default=0.0, description="null-space posture stiffness K_q toward home [N m/rad]"
    )


class RobotPublic(BaseModel):
    name: str
    dof: int
    joint_names: list[str]
    home_qpos: list[float] = Field(description="[rad]")
    home_ee_position: list[float] = Field(description="end effector at home, base frame [m]")
    timestep: float = Field(description="simulation time step [s]")
    default_gains: dict[str, GainsPublic] = Field(description="gain presets by name")
    torque_limits: list[float] = Field(default=[], description="motor limits +- [N m]")
    source: RobotSourceName = Field(
        default="built-in", description="built-in, or registered from an MJCF or Menagerie"
    )
    model_sha256: str = Field(default="", description="sha256 of the model's files")
    learning_rate: dict[str, float] = Field(
        default={}, description="eq. 13's r = alpha_t / K_p(low) per learning preset"
    )
    conversion: list[str] = Field(
        default=[], description="what registration changed in the model, and why"
    )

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


class RobotCreate(BaseModel):
    """A robot to register: its model as a zip of the MJCF and its meshes (base64), or a
    MuJoCo Menagerie model this service has, and the end effector (a body or a site)."""

    model_config = STRICT_INPUT

    name: str = Field(min_length=1, max_length=64, description="the robot's name")
    model_zip: Base64Bytes | None = Field(
        default=None,
        strict=False,  # base64 text in JSON (strict mode would want raw bytes)
        description="zip of the MJCF file and every file it references (base64)",
    )
    mjcf: str | None = Field(
        default=None,
        max_length=500,
        description="the MJCF's path in the zip (default: its one .xml)",
    )
    menagerie: str | None = Field(
        default=None,
        max_length=200,
        description="ROBOT[:MODEL] of MuJoCo Menagerie, instead of a zip",
    )
    ee_body: str | None = Field(default=None, max_length=200, description="end-effector body")
    ee_site: str | None = Field(default=None, max_length=200, description="end-effector site")
    base_body: str | None = Field(default=None, max_length=200, description="fixed base body")
    home_qpos: list[float] | None = Field(
        default=None, max_length=64, description="home posture [rad] (default: a keyframe)"
    )
    torque_limit_nm: list[float] | None = Field(
        default=None, max_length=64, description="motor limits [N m]: one, or one per joint"
    )
    gains: dict[str, Any] | None = Field(
        default=None,
        description='gains over the rule\'s: {"low": {"kp_n_per_m": 800}, "learning_rate": {...}}',
    )
