"""Each CMP's start posture (cmps.start_qpos): executions start there, not at home.

A JSON list Shape (nq,) [rad], nullable: rows from before this revision have none, and a job
computes it from the DMP's start y0 when it runs.

Revision ID: 0009
Revises: 0007
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0009"
down_revision: str | None = "0007"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

#: SQLite rebuilds the table to drop a column; the rebuild keeps its AUTOINCREMENT.
_SQLITE_TABLE = {"sqlite_autoincrement": True}


def upgrade() -> None:
    # A plain ADD COLUMN on both backends: no table rebuild on SQLite.
    op.add_column("cmps", sa.Column("start_qpos", sa.JSON(none_as_null=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("cmps", table_kwargs=_SQLITE_TABLE) as batch:
        batch.drop_column("start_qpos")
