"""Robots: the built-in arms' rows (seeded from the robot registry on first use, their
model bytes at the service's start) and the robots users register, with their model's
bytes, hash and definition (``server.learning.robots.registered``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from db.errors import DuplicateNameError, RecordNotFoundError
from db.models import CmpRecord, JobRecord, RobotRecord
from db.vocabulary import ACTIVE_JOB_STATUSES, RobotSource


def ensure_robot(
    session: Session, *, name: str, dof: int, joint_names: Sequence[str]
) -> RobotRecord:
    """The row of robot ``name``, inserted if missing (safe against concurrent inserts)."""
    values = {"name": name, "dof": int(dof), "joint_names": list(joint_names)}
    dialect = postgresql if _is_postgres(session) else sqlite
    session.execute(dialect.insert(RobotRecord).values(**values).on_conflict_do_nothing())
    return get_robot(session, name=name, for_update=True)


def get_robot(session: Session, *, name: str, for_update: bool = False) -> RobotRecord:
    """The row of robot ``name``; ``for_update`` locks it (PostgreSQL) until commit."""
    statement = select(RobotRecord).where(RobotRecord.name == name)
    if for_update:
        statement = statement.with_for_update()
    record = session.scalars(statement).one_or_none()
    if record is None:
        raise RecordNotFoundError("robot", name)
    return record


def _is_postgres(session: Session) -> bool:
    return session.get_bind().dialect.name == "postgresql"


@dataclass(frozen=True)
class RobotModel:
    """A robot row's model: where it comes from, its hash, zip and definition (None: none
    stored, a built-in row seeded before migration 0011 or by ``ensure_robot``)."""

    name: str
    source: str
    model_sha256: str | None
    model_zip: bytes | None
    definition: dict[str, Any] | None


def register_robot(
    session: Session,
    *,
    name: str,
    source: RobotSource,
    dof: int,
    joint_names: Sequence[str],
    model_sha256: str,
    model_zip: bytes,
    definition: dict[str, Any],
) -> RobotRecord:
    """Insert a user's robot; DuplicateNameError if the name is taken."""
    if session.get(RobotRecord, name) is not None:
        raise DuplicateNameError("robot", name)
    record = RobotRecord(
        name=name,
        source=source.value,
        dof=int(dof),
        joint_names=list(joint_names),
        model_sha256=model_sha256,
        model_zip=model_zip,
        definition=definition,
    )
    session.add(record)
    session.flush()
    return record


def seed_built_in(
    session: Session,
    *,
    name: str,
    dof: int,
    joint_names: Sequence[str],
    model_sha256: str,
    model_zip: bytes,
    definition: dict[str, Any],
) -> bool:
    """Store a built-in arm's model bytes (inserting its row if missing); True when written.

    A row whose hash is already ``model_sha256`` is left alone: every start checks, one
    writes. A different hash (this version ships another model) is overwritten: the CMPs
    keep the hash they were learned on in their gains record.
    """
    ensure_robot(session, name=name, dof=dof, joint_names=joint_names)
    record = get_robot(session, name=name, for_update=True)
    if record.model_sha256 == model_sha256 and record.source == RobotSource.BUILT_IN:
        return False
    record.source = RobotSource.BUILT_IN.value
    record.model_sha256 = model_sha256
    record.model_zip = model_zip
    record.definition = definition
    session.flush()
    return True


def registered_robots(session: Session) -> dict[str, tuple[str, str | None]]:
    """{name: (source, model_sha256)} of every row a user registered (no bytes read)."""
    statement = (
        select(RobotRecord.name, RobotRecord.source, RobotRecord.model_sha256)
        .where(RobotRecord.source != RobotSource.BUILT_IN.value)
        .order_by(RobotRecord.name)
    )
    return {str(n): (str(s), h) for n, s, h in session.execute(statement).all()}


def robot_head(session: Session, *, name: str) -> RobotModel:
    """The row's model without its bytes (``model_zip`` None); RecordNotFoundError if none."""
    row = session.execute(
        select(RobotRecord.source, RobotRecord.model_sha256, RobotRecord.definition).where(
            RobotRecord.name == name
        )
    ).one_or_none()
    if row is None:
        raise RecordNotFoundError("robot", name)
    return RobotModel(name, str(row[0]), row[1], None, row[2])


def robot_model(session: Session, *, name: str) -> RobotModel:
    """The row's model with its bytes; RecordNotFoundError if there is no such robot."""
    row = session.execute(
        select(
            RobotRecord.source,
            RobotRecord.model_sha256,
            RobotRecord.model_zip,
            RobotRecord.definition,
        ).where(RobotRecord.name == name)
    ).one_or_none()
    if row is None:
        raise RecordNotFoundError("robot", name)
    return RobotModel(name, str(row[0]), row[1], row[2], row[3])


@dataclass(frozen=True)
class RobotUsers:
    """What still uses a robot: how many CMPs, and which unfinished jobs (by id)."""

    cmps: int
    jobs: list[int]

    def __bool__(self) -> bool:
        return bool(self.cmps or self.jobs)


def robot_users(session: Session, *, name: str) -> RobotUsers:
    cmps = session.scalar(select(func.count()).where(CmpRecord.robot == name)) or 0
    active = [status.value for status in ACTIVE_JOB_STATUSES]
    jobs = session.scalars(
        select(JobRecord.id)
        .where(JobRecord.status.in_(active), JobRecord.params["robot"].as_string() == name)
        .order_by(JobRecord.id)
    ).all()
    return RobotUsers(int(cmps), [int(j) for j in jobs])


def delete_robot(session: Session, *, name: str) -> RobotRecord:
    """Delete robot ``name`` (the caller checks ``robot_users`` first: the CMPs' foreign
    key refuses it anyway); returns the deleted row."""
    record = get_robot(session, name=name, for_update=True)
    session.delete(record)
    session.flush()
    return record
