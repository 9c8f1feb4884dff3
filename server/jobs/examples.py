"""The database's learned CMPs of one robot and query space, as GPR examples."""

from __future__ import annotations

from sqlalchemy import select

from db.engine import Database
from db.models import CmpRecord, CmpStatus
from db.repository.cmps import cmp_value
from server.jobs.gains import compatible
from server.learning.cmp import Cmp
from server.learning.gpr.space import QUERY_SPACE_KEY, QuerySpace
from server.learning.robots import ImpedanceGains, load_robot


def learned_examples(
    db: Database,
    *,
    robot: str,
    space: QuerySpace,
    exclude_id: int | None = None,
    gains: ImpedanceGains | None = None,
) -> list[Cmp]:
    """Learned CMPs of ``robot`` in ``space`` whose TPs were learned under ``gains`` (default:
    the robot's low preset) on an exact engine (``server.jobs.gains.compatible``)."""
    if gains is None:
        gains = load_robot(robot).gains["low"]
    with db.read() as session:
        rows = session.scalars(
            select(CmpRecord)
            .where(
                CmpRecord.robot == robot,
                CmpRecord.query_space == space.name,
                CmpRecord.query_dim == space.n_dims,
                CmpRecord.status == CmpStatus.LEARNED.value,
            )
            .order_by(CmpRecord.id)
        ).all()
        examples = [
            cmp_value(row)
            for row in rows
            if row.id != exclude_id and row.tp and compatible(row.gains, gains)
        ]
    # The stored space name is authoritative; drop any stale tag in free metadata.
    return [
        Cmp(
            dmp=e.dmp,
            tp=e.tp,
            c=e.c,
            metadata={k: v for k, v in e.metadata.items() if k != QUERY_SPACE_KEY},
        )
        for e in examples
    ]
