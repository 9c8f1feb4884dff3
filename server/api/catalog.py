"""Robot descriptions from the registry, computed once per robot and process.

The registry is injectable (``create_app(robot_registry=...)``) so tests can add a robot
whose model is missing; by default it is :mod:`server.learning.robots`.
"""

from __future__ import annotations

import threading
from typing import Any, Protocol

from server.api.schemas.robots import GainsPublic, RobotPublic


class RobotRegistry(Protocol):
    def list_robots(self) -> list[str]: ...

    def load_robot(self, name: str) -> Any: ...


class RobotCatalog:
    def __init__(self, registry: RobotRegistry | None = None) -> None:
        self._registry = registry
        self._described: dict[str, RobotPublic] = {}
        self._lock = threading.Lock()

    @property
    def registry(self) -> RobotRegistry:
        if self._registry is None:
            # Imported on first use: MuJoCo loads only when a robot is needed, and from then
            # on its warnings go to the service's log (not to MUJOCO_LOG.TXT in the cwd).
            from server.learning import robots
            from server.logs import route_mujoco_warnings

            route_mujoco_warnings()
            self._registry = robots
        return self._registry

    def names(self) -> list[str]:
        return list(self.registry.list_robots())

    def describe(self, name: str) -> RobotPublic:
        """Raises InvalidInputError("robot") if unknown, ModelUnavailableError if unloadable."""
        with self._lock:
            if name not in self._described:
                self._described[name] = _describe(self.registry.load_robot(name))
            return self._described[name]


def _describe(robot: Any) -> RobotPublic:
    return RobotPublic(
        name=robot.name,
        dof=int(robot.dof),
        joint_names=list(robot.joint_names),
        home_qpos=[float(q) for q in robot.home_qpos],
        home_ee_position=[float(p) for p in robot.home_ee_position_m()],
        timestep=float(robot.timestep_s),
        default_gains={
            preset: GainsPublic(
                kp_n_per_m=gains.kp_n_per_m,
                kd_ns_per_m=gains.kd_ns_per_m,
                kn_nms_per_rad=gains.kn_nms_per_rad,
                ki=gains.ki,
            )
            for preset, gains in robot.gains.items()
        },
    )
