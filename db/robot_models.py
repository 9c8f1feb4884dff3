"""The robots of one database: the built-in arms of :mod:`server.learning.robots` and every
robot registered in its ``robots`` table, loaded from the model bytes stored there.

:class:`DatabaseRobots` has the registry's two calls, ``list_robots`` and ``load_robot``,
so the API's catalog, the job runner and the viewer take it where they took the module. A
registered robot is rebuilt from its row's zip and definition (no file on this machine is
read) and cached per process by (name, model hash, definition): a robot deleted and
registered again under the same name with another model is never served from the cache.
"""

from __future__ import annotations

import functools
import json
import threading
from typing import Any

from sqlalchemy.orm import Session

from db.engine import Database
from db.errors import RecordNotFoundError
from db.repository.robots import registered_robots, robot_head, robot_model, seed_built_in
from server.learning import robots as built_in
from server.learning.errors import InvalidInputError, ModelUnavailableError
from server.learning.robots import Robot
from server.learning.robots.bundle import ModelBundle
from server.learning.robots.registered import RobotDefinition, robot_from_definition

_CACHE: dict[tuple[str, str, str], Robot] = {}
_LOCK = threading.Lock()
#: The arms (not their scenes) whose model bytes the service stores at start.
BUILT_IN_ARMS = ("coman_arm", "iiwa14")


class DatabaseRobots:
    """``list_robots()`` / ``load_robot(name)`` over the built-in registry and ``database``."""

    def __init__(self, database: Database) -> None:
        self.database = database

    def list_robots(self) -> list[str]:
        """Every robot's name: the built-in ones, then the registered ones, each sorted."""
        with self.database.read() as session:
            registered = list(registered_robots(session))
        return [*built_in.list_robots(), *registered]

    def load_robot(self, name: str) -> Robot:
        """The robot ``name``; InvalidInputError("robot") if unknown, ModelUnavailableError
        if its model cannot be built here (as the built-in registry raises them)."""
        if name in built_in.list_robots():
            return built_in.load_robot(name)
        with self.database.read() as session:
            return load_in_session(session, name)


def load_in_session(session: Session, name: str) -> Robot:
    """``DatabaseRobots.load_robot`` inside an open session (a route's or a reader's)."""
    if name in built_in.list_robots():
        return built_in.load_robot(name)
    try:
        head = robot_head(session, name=name)
    except RecordNotFoundError:
        known = [*built_in.list_robots(), *registered_robots(session)]
        raise InvalidInputError(
            "robot", f"unknown robot {name!r}; known: {', '.join(known)}"
        ) from None
    if head.definition is None or head.model_sha256 is None:
        raise InvalidInputError("robot", f"unknown robot {name!r} (a row with no model)")
    key = (name, head.model_sha256, json.dumps(head.definition, sort_keys=True))
    with _LOCK:
        cached = _CACHE.get(key)
    if cached is not None:
        return cached
    robot = _build(session, name, head.model_sha256)
    with _LOCK:
        return _CACHE.setdefault(key, robot)


def _build(session: Session, name: str, sha256: str) -> Robot:
    stored = robot_model(session, name=name)
    if stored.model_zip is None or stored.definition is None:
        raise ModelUnavailableError(f"robot {name!r}: its model's bytes are missing")
    definition = RobotDefinition.from_dict(stored.definition)
    bundle = ModelBundle.from_zip(stored.model_zip, root=definition.root)
    if bundle.sha256 != sha256:
        raise ModelUnavailableError(
            f"robot {name!r}: the stored model hashes to {bundle.sha256[:12]}, its row says "
            f"{sha256[:12]} (the bytes are damaged)"
        )
    return robot_from_definition(name, bundle, definition)


def seed_built_in_models(database: Database) -> list[str]:
    """Store the built-in arms' model bytes, hash and gains in ``database`` (those whose
    model cannot be loaded here are skipped); the names written this time."""
    written = []
    for name in BUILT_IN_ARMS:
        try:
            robot, sha256, data, definition = _built_in_payload(name)
        except ModelUnavailableError:
            continue
        with database.transaction() as session:
            if seed_built_in(
                session,
                name=name,
                dof=robot.dof,
                joint_names=robot.joint_names,
                model_sha256=sha256,
                model_zip=data,
                definition=definition,
            ):
                written.append(name)
    return written


@functools.cache
def _built_in_payload(name: str) -> tuple[Robot, str, bytes, dict[str, Any]]:
    """(robot, sha256, zip, definition) of a built-in arm, made once per process (zipping
    the iiwa14's meshes takes most of a second; every service start checks the row)."""
    robot = built_in.load_robot(name)
    if robot.bundle_factory is None:
        raise ModelUnavailableError(f"robot {name!r} has no model bundle")
    bundle = robot.bundle_factory()
    return robot, bundle.sha256, bundle.to_zip(), built_in_definition(robot, bundle)


def built_in_definition(robot: Robot, bundle: ModelBundle) -> dict[str, Any]:
    """What a built-in arm's row records: its measured presets and where it comes from."""
    from dataclasses import asdict

    from server.learning.params import LEARNING_RATE

    return {
        "source": "built-in",
        "root": bundle.root,
        "gains": {preset: asdict(g) for preset, g in robot.gains.items()},
        "learning_rate": {p: rates[robot.name] for p, rates in LEARNING_RATE.items()},
        "home_qpos": [float(q) for q in robot.home_qpos],
        "torque_limit_nm": [float(t) for t in robot.torque_limit_nm],
        "ee_site": robot.ee_site,
        "description": robot.description,
    }


def clear_cache() -> None:
    """Forget the registered robots built so far (tests)."""
    with _LOCK:
        _CACHE.clear()
