"""Registering and deleting robots: what ``cmpdb robots add`` and POST /robots share.

A registration is decided once, here (``registered.define_robot``: conversion, armature,
gains by rule, the user's overrides), checked by building the robot from the bytes alone,
and stored: the model's zip, its sha256 and the definition in one ``robots`` row.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from db.engine import Database
from db.errors import DuplicateNameError
from db.repository import robots as repo
from db.robot_models import DatabaseRobots
from db.vocabulary import RobotSource
from server.learning import robots as built_in
from server.learning.errors import InvalidInputError, ModelUnavailableError
from server.learning.robots import Robot
from server.learning.robots.bundle import ModelBundle
from server.learning.robots.convert import ConversionOptions
from server.learning.robots.registered import define_robot, robot_from_definition

#: A robot's name: it appears in URLs, job params and file names.
NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_.-]{0,63}$")


class RobotInUseError(Exception):
    """CMPs or unfinished jobs use the robot (409)."""


class BuiltInRobotError(Exception):
    """A built-in arm cannot be deleted (409): its model is this version's code."""


@dataclass(frozen=True)
class Registered:
    """The stored robot and what its registration decided."""

    robot: Robot
    notes: tuple[str, ...]
    model_zip_bytes: int


def check_name(name: str) -> str:
    if not NAME_PATTERN.match(name):
        raise InvalidInputError(
            "name", "1-64 characters: a letter, then letters, digits, '_', '.' or '-'"
        )
    if name in built_in.list_robots():
        raise InvalidInputError("name", f"{name!r} is a built-in robot; pick another name")
    return name


def menagerie_bundle(reference: str) -> tuple[ModelBundle, str]:
    """(bundle, "robot:model") of a MuJoCo Menagerie model, ``ROBOT[:MODEL]`` (MODEL: the
    robot's default model). The mujoco-menagerie package finds it (MENAGERIE_ROOT or its
    download cache)."""
    robot, _, model = reference.partition(":")
    try:
        import mujoco_menagerie

        entry = mujoco_menagerie.get(robot)
        model = model or str(entry.default_model)
        path = entry.xml(model)
    except Exception as exc:  # unknown robot or model, no download: all mean "not here"
        raise ModelUnavailableError(
            f"menagerie model {reference!r} is not available here: {exc} (set MENAGERIE_ROOT "
            "to a folder of Menagerie models, or let mujoco-menagerie download it)"
        ) from exc
    return ModelBundle.from_file(path), f"{robot}:{model}"


def register(
    database: Database,
    *,
    name: str,
    bundle: ModelBundle,
    options: ConversionOptions,
    source: RobotSource,
    origin: str = "",
    gains: Mapping[str, Any] | None = None,
) -> Registered:
    """Convert, derive the gains, check and store robot ``name``. Raises InvalidInputError
    (the model or an option; ConversionError is one) or DuplicateNameError."""
    check_name(name)
    with database.read() as session:
        if name in repo.registered_robots(session):
            raise DuplicateNameError("robot", name)
    definition = define_robot(bundle, options, source=source.value, origin=origin, overrides=gains)
    robot = robot_from_definition(name, bundle, definition)
    robot.model  # noqa: B018 (compiles it: the stored robot is known to build from its bytes)
    data = bundle.to_zip()
    with database.transaction() as session:
        repo.register_robot(
            session,
            name=name,
            source=source,
            dof=robot.dof,
            joint_names=robot.joint_names,
            model_sha256=bundle.sha256,
            model_zip=data,
            definition=definition.to_dict(),
        )
    return Registered(robot, definition.conversion.notes, len(data))


def delete(session: Session, *, name: str) -> None:
    """Delete the registered robot ``name`` (not committed); RobotInUseError while CMPs or
    unfinished jobs use it, InvalidInputError for a built-in arm."""
    if name in built_in.list_robots():
        raise BuiltInRobotError(f"{name!r} is a built-in robot: it cannot be deleted")
    repo.get_robot(session, name=name)  # RecordNotFoundError: 404
    users = repo.robot_users(session, name=name)
    if users:
        jobs = f" and unfinished job(s) {', '.join(map(str, users.jobs))}" if users.jobs else ""
        raise RobotInUseError(
            f"robot {name!r} is used by {users.cmps} CMP(s){jobs}: delete those first"
        )
    repo.delete_robot(session, name=name)


def loader(database: Database) -> DatabaseRobots:
    """The robots of ``database`` (built-in and registered), for ``load_robot``."""
    return DatabaseRobots(database)
