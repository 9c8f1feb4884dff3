"""Robot descriptions from the registry, computed once per robot object and process.

The registry is injectable (``create_app(robot_registry=...)``) so tests can add a robot
whose model is missing; by default it is the database's (``db.robot_models``): the built-in
arms of :mod:`server.learning.robots` and the robots registered in the database. A robot
registered again under its name (another model) is another object: described afresh.
"""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING, Any, Protocol

from server.api.schemas.robots import GainsPublic, RobotPublic

if TYPE_CHECKING:
    from db.engine import Database


class RobotRegistry(Protocol):
    def list_robots(self) -> list[str]: ...

    def load_robot(self, name: str) -> Any: ...


class RobotCatalog:
    def __init__(
        self, registry: RobotRegistry | None = None, database: Database | None = None
    ) -> None:
        self._registry = registry
        self._database = database
        self._described: dict[str, tuple[Any, RobotPublic]] = {}
        self._lock = threading.Lock()

    @property
    def registry(self) -> RobotRegistry:
        if self._registry is None:
            # Imported on first use: MuJoCo loads only when a robot is needed, and from then
            # on its warnings go to the service's log (not to MUJOCO_LOG.TXT in the cwd).
            from server.logs import route_mujoco_warnings

            route_mujoco_warnings()
            if self._database is not None:
                from db.robot_models import DatabaseRobots

                self._registry = DatabaseRobots(self._database)
            else:
                from server.learning import robots

                self._registry = robots
        return self._registry

    def names(self) -> list[str]:
        return list(self.registry.list_robots())

    def describe(self, name: str) -> RobotPublic:
        """Raises InvalidInputError("robot") if unknown, ModelUnavailableError if unloadable."""
        robot = self.registry.load_robot(name)  # cached by the registry
        with self._lock:
            known = self._described.get(name)
            if known is None or known[0] is not robot:
                known = self._described[name] = (robot, _describe(robot))
            return known[1]

    def forget(self, name: str) -> None:
        """Drop ``name``'s description (it was deleted)."""
        with self._lock:
            self._described.pop(name, None)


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
                kq_nm_per_rad=getattr(gains, "kq_nm_per_rad", 0.0),
            )
            for preset, gains in robot.gains.items()
        },
        torque_limits=[float(t) for t in robot.torque_limit_nm],
        source=getattr(robot, "source", "built-in"),
        model_sha256=_model_sha256(robot),
        learning_rate=_learning_rate(robot),
        conversion=list(getattr(robot, "conversion_notes", ())),
    )


def _model_sha256(robot: Any) -> str:
    """The robot's model hash; "" when its files cannot be read here."""
    from server.learning.errors import ModelUnavailableError

    try:
        return str(getattr(robot, "model_sha256", ""))
    except (ModelUnavailableError, OSError):
        return ""


def _learning_rate(robot: Any) -> dict[str, float]:
    """eq. 13's r per learning preset: the robot's own, else the built-in table's."""
    own = dict(getattr(robot, "learning_rate", {}) or {})
    if own:
        return {k: float(v) for k, v in own.items()}
    from server.learning.params import DEFAULT_LEARNING_RATE, LEARNING_RATE

    arm = getattr(robot, "arm", "") or robot.name
    return {p: float(rates.get(arm, DEFAULT_LEARNING_RATE)) for p, rates in LEARNING_RATE.items()}
