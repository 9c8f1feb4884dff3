"""CMP reads: by id, its version alone (for cached reads), filtered pages, query spaces."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import ColumnElement, Connection, bindparam, func, select
from sqlalchemy.orm import Session

from db.errors import RecordNotFoundError
from db.models import CmpRecord, CmpStatus


def get_cmp(session: Session, *, cmp_id: int) -> CmpRecord:
    record = session.get(CmpRecord, cmp_id)
    if record is None:
        raise RecordNotFoundError("cmp", cmp_id)
    return record


#: Built once: the hot path of GET /cmps/{id} skips statement construction and the ORM.
_VERSION_OF = select(CmpRecord.version).where(CmpRecord.id == bindparam("cmp_id"))


def get_cmp_version(bind: Session | Connection, *, cmp_id: int) -> int:
    """The row's version only: the cheap check behind cached reads (a Connection skips the
    ORM session's overhead)."""
    connection = bind.connection() if isinstance(bind, Session) else bind
    version = connection.execute(_VERSION_OF, {"cmp_id": cmp_id}).scalar()
    if version is None:
        raise RecordNotFoundError("cmp", cmp_id)
    return version


def list_cmps(
    session: Session,
    *,
    robot: str | None = None,
    status: CmpStatus | None = None,
    query_space: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> tuple[list[CmpRecord], int]:
    """One page of CMPs ordered by id, and the number matching the filters."""
    conditions = _filters(robot=robot, status=status, query_space=query_space)
    page = session.scalars(
        select(CmpRecord).where(*conditions).order_by(CmpRecord.id).limit(limit).offset(offset)
    ).all()
    return list(page), _count(session, conditions)


def list_cmp_versions(
    session: Session,
    *,
    robot: str | None = None,
    status: CmpStatus | None = None,
    query_space: str | None = None,
    limit: int = 100,
    offset: int = 0,
) -> tuple[list[tuple[int, int]], int]:
    """Like :func:`list_cmps` but only (id, version) per row: for cached reads."""
    conditions = _filters(robot=robot, status=status, query_space=query_space)
    rows = session.execute(
        select(CmpRecord.id, CmpRecord.version)
        .where(*conditions)
        .order_by(CmpRecord.id)
        .limit(limit)
        .offset(offset)
    ).all()
    return [(int(row[0]), int(row[1])) for row in rows], _count(session, conditions)


def get_cmps(session: Session, *, cmp_ids: Sequence[int]) -> list[CmpRecord]:
    """The rows of ``cmp_ids`` that exist, ordered by id."""
    if not cmp_ids:
        return []
    statement = select(CmpRecord).where(CmpRecord.id.in_(cmp_ids)).order_by(CmpRecord.id)
    return list(session.scalars(statement).all())


def _filters(
    *, robot: str | None, status: CmpStatus | None, query_space: str | None
) -> list[ColumnElement[bool]]:
    conditions = []
    if robot is not None:
        conditions.append(CmpRecord.robot == robot)
    if status is not None:
        conditions.append(CmpRecord.status == CmpStatus(status).value)
    if query_space is not None:
        conditions.append(CmpRecord.query_space == query_space)
    return conditions


def _count(session: Session, conditions: list[ColumnElement[bool]]) -> int:
    return int(session.scalar(select(func.count()).select_from(CmpRecord).where(*conditions)) or 0)


def query_space_dim(session: Session, *, robot: str, query_space: str) -> int | None:
    """Dimension of the robot's CMPs in ``query_space``, None when it has none."""
    return session.scalar(
        select(CmpRecord.query_dim)
        .where(CmpRecord.robot == robot, CmpRecord.query_space == query_space)
        .limit(1)
    )
