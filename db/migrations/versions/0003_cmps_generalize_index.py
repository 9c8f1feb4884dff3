"""Covering index of the generalize version-token query (learned_spaces).

``POST /generalize`` first reads, per query space of a robot's learned CMPs, a version token
(count, sum of ids, sum of row versions, newest updated_at). With this index that query
reads the index alone: equality on (robot, status), groups in (query_space, query_dim)
order, and the aggregated columns at the end. ``id`` is listed for PostgreSQL, whose
index-only scans need every column read in the index (SQLite keeps the rowid anyway).

Revision ID: 0003
Revises: 0002
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEX = "ix_cmps_generalize_version"
COLUMNS = ["robot", "status", "query_space", "query_dim", "version", "updated_at", "id"]


def upgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        batch.create_index(INDEX, COLUMNS, unique=False)


def downgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        batch.drop_index(INDEX)
