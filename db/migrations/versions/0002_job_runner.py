"""Job runner state: cancel flag, status history, worker; iteration query index.

Revision ID: 0002
Revises: 0001
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(
            sa.Column("cancel_requested", sa.Boolean(), nullable=False, server_default=sa.false())
        )
        batch.add_column(
            sa.Column("status_history", sa.JSON(), nullable=False, server_default="[]")
        )
        batch.add_column(sa.Column("worker", sa.String(length=200), nullable=True))
    with op.batch_alter_table("job_iterations") as batch:
        batch.add_column(sa.Column("query_index", sa.Integer(), nullable=False, server_default="0"))
        batch.add_column(
            sa.Column("query_iteration", sa.Integer(), nullable=False, server_default="0")
        )


def downgrade() -> None:
    with op.batch_alter_table("job_iterations") as batch:
        batch.drop_column("query_iteration")
        batch.drop_column("query_index")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("worker")
        batch.drop_column("status_history")
        batch.drop_column("cancel_requested")
