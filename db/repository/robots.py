"""Robots referenced by CMPs. Rows are seeded from the robot registry on first use."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from db.errors import RecordNotFoundError
from db.models import RobotRecord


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
