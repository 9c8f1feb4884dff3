"""The fit report of a CMP's DMP (issue 22): smoothing, residual, noise, spread.

A JSON column, NULL for the CMPs stored before, which were fitted without a report.

Revision ID: 0010
Revises: 0009
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0010"
down_revision: str | None = "0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        batch.add_column(sa.Column("fit", sa.JSON(), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        batch.drop_column("fit")
