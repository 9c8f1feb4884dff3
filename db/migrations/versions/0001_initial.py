"""Initial schema: robots, cmps, jobs, job_iterations.

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-13 05:12:28.525330
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "jobs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("type", sa.String(length=32), nullable=False),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("params", sa.JSON(), nullable=False),
        sa.Column("result_cmp_ids", sa.JSON(), nullable=False),
        sa.Column("failure_reason", sa.Text(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint(
            "status IN ('queued', 'running', 'succeeded', 'failed', 'cancelled', 'interrupted')",
            name=op.f("ck_jobs_status"),
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_jobs")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.create_index("ix_jobs_status", ["status"], unique=False)

    op.create_table(
        "robots",
        sa.Column("name", sa.String(length=64), nullable=False),
        sa.Column("dof", sa.Integer(), nullable=False),
        sa.Column("joint_names", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.PrimaryKeyConstraint("name", name=op.f("pk_robots")),
    )
    op.create_table(
        "cmps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("robot", sa.String(length=64), nullable=False),
        sa.Column("name", sa.String(length=200), nullable=False),
        sa.Column("query_space", sa.String(length=64), nullable=False),
        sa.Column("query_dim", sa.Integer(), nullable=False),
        sa.Column("query", sa.JSON(), nullable=False),
        sa.Column("dmp", sa.JSON(), nullable=False),
        sa.Column("tp", sa.JSON(), nullable=True),
        sa.Column("gains", sa.JSON(), nullable=True),
        sa.Column("e_p", sa.Double(), nullable=True),
        sa.Column("mean_error_m", sa.Double(), nullable=True),
        sa.Column("status", sa.String(length=16), nullable=False),
        sa.Column("provenance", sa.String(length=32), nullable=False),
        sa.Column("source_job_id", sa.Integer(), nullable=True),
        sa.Column("metadata", sa.JSON(), nullable=False),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.Column("version", sa.Integer(), nullable=False),
        sa.CheckConstraint(
            "provenance IN ('zero', 'generalized', 'learned_from_generalized', 'imported')",
            name=op.f("ck_cmps_provenance"),
        ),
        sa.CheckConstraint("status IN ('untrained', 'learned')", name=op.f("ck_cmps_status")),
        sa.CheckConstraint("query_dim >= 1", name=op.f("ck_cmps_query_dim")),
        sa.ForeignKeyConstraint(
            ["robot"], ["robots.name"], name=op.f("fk_cmps_robot_robots"), ondelete="RESTRICT"
        ),
        sa.ForeignKeyConstraint(
            ["source_job_id"],
            ["jobs.id"],
            name=op.f("fk_cmps_source_job_id_jobs"),
            ondelete="SET NULL",
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_cmps")),
        sqlite_autoincrement=True,
    )
    with op.batch_alter_table("cmps", schema=None) as batch_op:
        batch_op.create_index("ix_cmps_robot_query_space", ["robot", "query_space"], unique=False)
        batch_op.create_index("ix_cmps_robot_status", ["robot", "status"], unique=False)
        batch_op.create_index(batch_op.f("ix_cmps_source_job_id"), ["source_job_id"], unique=False)

    op.create_table(
        "job_iterations",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("iteration", sa.Integer(), nullable=False),
        sa.Column("e_p", sa.Double(), nullable=False),
        sa.Column("mean_error_m", sa.Double(), nullable=False),
        sa.Column("max_error_m", sa.Double(), nullable=False),
        sa.Column("final_error_m", sa.Double(), nullable=False),
        sa.Column("peak_torque_nm", sa.Double(), nullable=False),
        sa.Column("tp_w", sa.JSON(), nullable=True),
        sa.Column("trajectory", sa.JSON(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["job_id"], ["jobs.id"], name=op.f("fk_job_iterations_job_id_jobs"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_job_iterations")),
        sa.UniqueConstraint("job_id", "iteration", name=op.f("uq_job_iterations_job_id")),
    )
    with op.batch_alter_table("job_iterations", schema=None) as batch_op:
        batch_op.create_index(batch_op.f("ix_job_iterations_job_id"), ["job_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("job_iterations", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_job_iterations_job_id"))

    op.drop_table("job_iterations")
    with op.batch_alter_table("cmps", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_cmps_source_job_id"))
        batch_op.drop_index("ix_cmps_robot_status")
        batch_op.drop_index("ix_cmps_robot_query_space")

    op.drop_table("cmps")
    op.drop_table("robots")
    with op.batch_alter_table("jobs", schema=None) as batch_op:
        batch_op.drop_index("ix_jobs_status")

    op.drop_table("jobs")
