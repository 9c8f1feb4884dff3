"""Reads behind generalization: a robot's learned query spaces with a version token each,
and the learned CMPs of one space (the examples of eq. 15-16).

``learned_example`` is the one place a learned row becomes a GPR example; POST /generalize
(through ``server.jobs.gpr_examples.LearnedSource``) and the jobs (``learned_examples``) use it.
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass

from sqlalchemy import ColumnElement, func, select
from sqlalchemy.orm import Session

from db.models import CmpRecord, CmpStatus
from db.repository.cmps import cmp_value
from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import QUERY_SPACE_KEY


@dataclass(frozen=True)
class LearnedSpace:
    """A query space holding ``count`` learned CMPs of one robot, all of dimension ``dim``.

    ``version`` changes whenever the set of those CMPs or any of them changes: ``count`` and
    the sum of ids catch deletions and status changes (ids are never reused), the sum of row
    versions catches every ORM update (each increments its row's version), and the newest
    ``updated_at`` catches a row turning learned while another one leaves the set.
    """

    name: str
    dim: int
    count: int
    version: Hashable


def learned_spaces(session: Session, *, robot: str) -> list[LearnedSpace]:
    """Every query space with learned CMPs of ``robot``, ordered by name (one query)."""
    rows = session.execute(
        select(
            CmpRecord.query_space,
            CmpRecord.query_dim,
            func.count(),
            func.sum(CmpRecord.id),
            func.sum(CmpRecord.version),
            func.max(CmpRecord.updated_at),
        )
        .where(CmpRecord.robot == robot, CmpRecord.status == CmpStatus.LEARNED.value)
        .group_by(CmpRecord.query_space, CmpRecord.query_dim)
        .order_by(CmpRecord.query_space)
    ).all()
    return [
        LearnedSpace(
            name=str(name),
            dim=int(dim),
            count=int(count),
            version=(int(count), int(id_sum), int(version_sum), str(newest)),
        )
        for name, dim, count, id_sum, version_sum, newest in rows
    ]


def robot_query_spaces(session: Session, *, robot: str) -> list[str]:
    """Names of every query space ``robot`` has CMPs in (any status), sorted."""
    statement = (
        select(CmpRecord.query_space)
        .where(CmpRecord.robot == robot)
        .distinct()
        .order_by(CmpRecord.query_space)
    )
    return [str(name) for name in session.scalars(statement).all()]


def learned_cmps(
    session: Session, *, robot: str, query_space: str, query_dim: int | None = None
) -> list[CmpRecord]:
    """The learned CMPs of ``robot`` in ``query_space`` (of ``query_dim``), ordered by id."""
    conditions = [] if query_dim is None else [CmpRecord.query_dim == query_dim]
    statement = (
        select(CmpRecord).where(*_learned(robot, query_space), *conditions).order_by(CmpRecord.id)
    )
    return list(session.scalars(statement).all())


def learned_example(record: CmpRecord, index: int = 0) -> Cmp:
    """A learned row as GPR example ``index``. The row's query_space column is the authority
    on its space (one dimension per robot and space is enforced on write), so a space
    recorded in the free metadata is dropped rather than allowed to contradict it."""
    if record.tp is None:
        raise InvalidInputError(f"examples[{index}].tp", "missing on a learned CMP")
    metadata = {key: value for key, value in record.meta.items() if key != QUERY_SPACE_KEY}
    return cmp_value(record, metadata=metadata)


#: Above this many ids, loading every learned row and filtering beats an IN list.
MAX_IN_LIST = 500


def learned_revisions(session: Session, *, robot: str, query_space: str) -> dict[int, int]:
    """{id: version} of the learned CMPs of ``robot`` in ``query_space`` (from the index
    alone: both columns are in ix_cmps_generalize_version)."""
    statement = (
        select(CmpRecord.id, CmpRecord.version)
        .where(*_learned(robot, query_space))
        .order_by(CmpRecord.id)
    )
    return {int(key): int(version) for key, version in session.execute(statement).all()}


def learned_cmps_by_id(
    session: Session, *, robot: str, query_space: str, ids: set[int]
) -> list[CmpRecord]:
    """The learned CMPs among ``ids`` (of ``robot`` in ``query_space``), ordered by id."""
    if len(ids) > MAX_IN_LIST:
        rows = learned_cmps(session, robot=robot, query_space=query_space)
        return [row for row in rows if row.id in ids]
    statement = (
        select(CmpRecord)
        .where(*_learned(robot, query_space), CmpRecord.id.in_(ids))
        .order_by(CmpRecord.id)
    )
    return list(session.scalars(statement).all())


def _learned(robot: str, query_space: str) -> tuple[ColumnElement[bool], ...]:
    """The rows that are examples of ``robot`` in ``query_space``: learned ones."""
    return (
        CmpRecord.robot == robot,
        CmpRecord.query_space == query_space,
        CmpRecord.status == CmpStatus.LEARNED.value,
    )
