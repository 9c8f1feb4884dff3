"""Robots a user registers: the model's bytes, their hash and the robot's definition.

``source`` says where the model comes from ("built-in": this version's code; "mjcf" or
"menagerie": registered by a user), ``model_zip`` holds its MJCF and assets (a deflated
zip, ``server.learning.robots.bundle``), ``model_sha256`` their hash, and ``definition``
the conversion, gains and learning rates decided at registration. Rows from before are
the built-in arms (and test robots): "built-in", without bytes until the service seeds them.

Revision ID: 0011
Revises: 0010
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0011"
down_revision: str | None = "0010"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

SOURCES = "'built-in', 'mjcf', 'menagerie'"


def upgrade() -> None:
    with op.batch_alter_table("robots") as batch:
        batch.add_column(
            sa.Column("source", sa.String(16), nullable=False, server_default="built-in")
        )
        batch.add_column(sa.Column("model_sha256", sa.String(64), nullable=True))
        batch.add_column(sa.Column("model_zip", sa.LargeBinary(), nullable=True))
        batch.add_column(sa.Column("definition", sa.JSON(none_as_null=True), nullable=True))
        batch.create_check_constraint(op.f("ck_robots_source"), f"source IN ({SOURCES})")


def downgrade() -> None:
    with op.batch_alter_table("robots") as batch:
        batch.drop_constraint(op.f("ck_robots_source"), type_="check")
        batch.drop_column("definition")
        batch.drop_column("model_zip")
        batch.drop_column("model_sha256")
        batch.drop_column("source")
