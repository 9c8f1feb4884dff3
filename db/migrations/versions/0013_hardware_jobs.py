"""Hardware jobs (issue 24): the job status "waiting", the provenance "learned_on_hardware",
and the hardware_sessions table (the robot client that holds each hardware job).

Revision ID: 0013
Revises: 0012
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0013"
down_revision: str | None = "0012"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

_STATUSES = ("queued", "running", "succeeded", "partial", "failed", "cancelled", "interrupted")
_PROVENANCES = ("zero", "generalized", "learned_from_generalized", "imported")
#: Both tables keep AUTOINCREMENT through SQLite's batch rebuild (ids are never reused).
_SQLITE_TABLE = {"sqlite_autoincrement": True}


def _one_of(column: str, values: Sequence[str]) -> str:
    return f"{column} IN (" + ", ".join(f"'{value}'" for value in values) + ")"


def upgrade() -> None:
    with op.batch_alter_table("jobs", table_kwargs=_SQLITE_TABLE) as batch:
        batch.drop_constraint(op.f("ck_jobs_status"), type_="check")
        batch.create_check_constraint(
            op.f("ck_jobs_status"), _one_of("status", ("queued", "waiting", *_STATUSES[1:]))
        )
    with op.batch_alter_table("cmps", table_kwargs=_SQLITE_TABLE) as batch:
        batch.drop_constraint(op.f("ck_cmps_provenance"), type_="check")
        batch.create_check_constraint(
            op.f("ck_cmps_provenance"),
            _one_of("provenance", (*_PROVENANCES, "learned_on_hardware")),
        )
    op.create_table(
        "hardware_sessions",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("mode", sa.String(32), nullable=False),
        sa.Column("claim_sha256", sa.String(64), nullable=True),
        sa.Column("client", sa.String(300), nullable=True),
        sa.Column("claimed_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("last_seen_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("next_sequence", sa.Integer(), nullable=False),
        sa.Column("learn_next", sa.Boolean(), nullable=False),
        sa.Column("w", sa.JSON(), nullable=False),
        sa.Column("covariance", sa.JSON(none_as_null=True), nullable=True),
        sa.Column("last_digest", sa.String(64), nullable=True),
        sa.Column("last_reply", sa.JSON(none_as_null=True), nullable=True),
        sa.ForeignKeyConstraint(
            ["job_id"],
            ["jobs.id"],
            name=op.f("fk_hardware_sessions_job_id_jobs"),
            ondelete="CASCADE",
        ),
        sa.PrimaryKeyConstraint("job_id", name=op.f("pk_hardware_sessions")),
    )


def downgrade() -> None:
    op.drop_table("hardware_sessions")
    # Rows the older schema cannot hold: a hardware CMP reads as imported (its TP came from
    # outside the simulation), a waiting job as interrupted (resumable, as it was).
    op.execute("UPDATE cmps SET provenance = 'imported' WHERE provenance = 'learned_on_hardware'")
    op.execute("UPDATE jobs SET status = 'interrupted' WHERE status = 'waiting'")
    with op.batch_alter_table("cmps", table_kwargs=_SQLITE_TABLE) as batch:
        batch.drop_constraint(op.f("ck_cmps_provenance"), type_="check")
        batch.create_check_constraint(
            op.f("ck_cmps_provenance"), _one_of("provenance", _PROVENANCES)
        )
    with op.batch_alter_table("jobs", table_kwargs=_SQLITE_TABLE) as batch:
        batch.drop_constraint(op.f("ck_jobs_status"), type_="check")
        batch.create_check_constraint(op.f("ck_jobs_status"), _one_of("status", _STATUSES))
