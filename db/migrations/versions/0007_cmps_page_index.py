"""Covering indexes of the CMP list pages (GET /cmps, and GET /cmps?robot=...).

A page reads (id, version) per row and then serves the bodies from the API's cache. Without
these indexes SQLite walks the table itself, and ``version``, the row's last column, sits
behind the DMP and TP JSON: every row skipped by OFFSET or read costs its overflow pages.
Measured on the load benchmark's 1,200 CMPs: 0.32 ms per page without, 0.02 ms with.

Revision ID: 0007
Revises: 0006
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0007"
down_revision: str | None = "0006"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

INDEXES = {
    "ix_cmps_page": ["id", "version"],
    "ix_cmps_robot_page": ["robot", "id", "version"],
}


def upgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        for name, columns in INDEXES.items():
            batch.create_index(name, columns, unique=False)


def downgrade() -> None:
    with op.batch_alter_table("cmps") as batch:
        for name in INDEXES:
            batch.drop_index(name)
