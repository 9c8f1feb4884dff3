"""Tables: robots, cmps, jobs, job_iterations (SQLAlchemy 2.0 typed mappings).

Arrays are JSON lists (see :mod:`db`); the DMP and TP columns hold exactly
``Dmp.to_dict()`` / ``TorquePrimitive.to_dict()`` of the learning core, so a row converts
back to a validated value type without any reshaping.
"""

from __future__ import annotations

from datetime import datetime
from enum import StrEnum
from typing import Any

from sqlalchemy import (
    JSON,
    CheckConstraint,
    Double,
    ForeignKey,
    Index,
    LargeBinary,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.orm import Mapped, mapped_column

from db.base import Base, utcnow

# The vocabularies live in db.vocabulary; importing them from here keeps working.
from db.vocabulary import CmpStatus, JobStatus, Provenance, RobotSource, Role

#: Python None is SQL NULL (not the JSON text 'null'), so "IS NULL" means "no TP".
NULLABLE_JSON = JSON(none_as_null=True)


def _one_of(column: str, enum: type[StrEnum]) -> CheckConstraint:
    values = ", ".join(f"'{member.value}'" for member in enum)
    return CheckConstraint(f"{column} IN ({values})", name=column)


class RobotRecord(Base):
    """A robot: a built-in arm (seeded from the robot registry) or one a user registered,
    whose model's bytes live here (migration 0011) so every worker loads the same model."""

    __tablename__ = "robots"
    __table_args__ = (_one_of("source", RobotSource),)

    name: Mapped[str] = mapped_column(String(64), primary_key=True)
    dof: Mapped[int]
    joint_names: Mapped[list[str]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    #: "built-in" (the code's own model), "mjcf" or "menagerie" (registered by a user).
    source: Mapped[str] = mapped_column(
        String(16), default=RobotSource.BUILT_IN.value, server_default=RobotSource.BUILT_IN.value
    )
    #: sha256 of the model's files (``ModelBundle.sha256``); None for a row seeded before it.
    model_sha256: Mapped[str | None] = mapped_column(String(64))
    #: ``ModelBundle.to_zip()``: the MJCF and its assets. Loaded only when asked for.
    model_zip: Mapped[bytes | None] = mapped_column(LargeBinary, deferred=True)
    #: ``RobotDefinition.to_dict()``: conversion, gains, learning rates, the rule's inputs.
    definition: Mapped[dict[str, Any] | None] = mapped_column(NULLABLE_JSON)


class CmpRecord(Base):
    """One compliant movement primitive h(t) = [p_d(t), tau_f(t)] (eq. 1) and its query c."""

    __tablename__ = "cmps"
    __table_args__ = (
        _one_of("status", CmpStatus),
        _one_of("provenance", Provenance),
        CheckConstraint("query_dim >= 1", name="query_dim"),
        Index("ix_cmps_robot_query_space", "robot", "query_space"),
        Index("ix_cmps_robot_status", "robot", "status"),
        # Covers the generalize version-token query (db.repository.generalize.learned_spaces):
        # it is answered from the index alone (migration 0003).
        Index(
            "ix_cmps_generalize_version",
            *("robot", "status", "query_space", "query_dim", "version", "updated_at", "id"),
        ),
        # Cover the list pages' (id, version) reads, all CMPs or one robot's (migration 0007).
        Index("ix_cmps_page", "id", "version"),
        Index("ix_cmps_robot_page", "robot", "id", "version"),
        # Ids are never reused (SQLite would reuse the largest after a delete): exported ids,
        # job results and the API's (id, version) cache stay unambiguous.
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    robot: Mapped[str] = mapped_column(ForeignKey("robots.name", ondelete="RESTRICT"))
    name: Mapped[str] = mapped_column(String(200))
    #: Meaning of the query vector (e.g. "goal_offset"); CMPs of one robot and space share
    #: one dimension, so a GPR over them (eq. 15-16) never mixes spaces.
    query_space: Mapped[str] = mapped_column(String(64))
    query_dim: Mapped[int]
    #: The query c, Shape (query_dim,).
    query: Mapped[list[float]]
    #: ``Dmp.to_dict()``: w Shape (D, N), y0 and g Shape (D,) [m], tau_s [s], alpha_z, ...
    dmp: Mapped[dict[str, Any]]
    #: How the DMP fits its demonstrations: ``FitReport.to_dict()`` (the smoothing, residual,
    #: noise assumed and per-demonstration spread [m]); None for CMPs stored before (0010),
    #: made by code (expand) or imported without one.
    fit: Mapped[dict[str, Any] | None] = mapped_column(NULLABLE_JSON)
    #: ``TorquePrimitive.to_dict()`` (w Shape (M, N) [N m], tau_s, alpha_s), None untrained.
    tp: Mapped[dict[str, Any] | None] = mapped_column(NULLABLE_JSON)
    #: Impedance gains the TP was learned with (kp_n_per_m, kd_ns_per_m, ...), None if none.
    gains: Mapped[dict[str, Any] | None] = mapped_column(NULLABLE_JSON)
    #: Last verified summed tracking error e_p (eq. 14) [m] and mean error [m].
    e_p: Mapped[float | None] = mapped_column(Double)
    mean_error_m: Mapped[float | None] = mapped_column(Double)
    status: Mapped[str] = mapped_column(String(16), default=CmpStatus.UNTRAINED.value)
    provenance: Mapped[str] = mapped_column(String(32))
    source_job_id: Mapped[int | None] = mapped_column(
        ForeignKey("jobs.id", ondelete="SET NULL"), index=True
    )
    #: The posture every execution of the CMP starts from, at rest: the IK posture of the
    #: DMP's start y0 (``server.learning.workspace.start_posture``), Shape (nq,) [rad]. None
    #: on rows from before migration 0009, and on a generalized estimate or an import whose
    #: start the arm cannot reach: a job computes it from y0 (and refuses what it cannot run).
    start_qpos: Mapped[list[float] | None] = mapped_column(NULLABLE_JSON)
    #: Free user metadata (JSON object). The attribute avoids SQLAlchemy's ``metadata``.
    meta: Mapped[dict[str, Any]] = mapped_column("metadata", default=dict)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    #: Optimistic concurrency: every UPDATE checks and increments it.
    version: Mapped[int] = mapped_column()

    __mapper_args__ = {"version_id_col": version}  # noqa: RUF012


class JobRecord(Base):
    """A background job (learn, expand, ...). The runner that fills it is issue 6."""

    __tablename__ = "jobs"
    __table_args__ = (
        _one_of("status", JobStatus),
        Index("ix_jobs_status", "status"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(primary_key=True)
    type: Mapped[str] = mapped_column(String(32))
    status: Mapped[str] = mapped_column(String(16), default=JobStatus.QUEUED.value)
    params: Mapped[dict[str, Any]] = mapped_column(default=dict)
    result_cmp_ids: Mapped[list[int]] = mapped_column(default=list)
    #: Expand jobs: one entry per finished query, in query order: {"index", "outcome"
    #: (db.vocabulary.ExpandOutcome), "cmp_id", "iterations", "executions",
    #: "initial_mean_error_m", "final_mean_error_m", "reason"}. Resume goes on after them.
    query_results: Mapped[list[dict[str, Any]]] = mapped_column(JSON, default=list)
    failure_reason: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    updated_at: Mapped[datetime] = mapped_column(default=utcnow, onupdate=utcnow)
    #: Set by POST /jobs/{id}/cancel; the runner stops within one iteration.
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    #: Every status the job has been in, in order (the SSE stream replays them).
    status_history: Mapped[list[str]] = mapped_column(default=list)
    #: Which worker holds it ("embedded:<pid>" or "procrastinate:<job id>").
    worker: Mapped[str | None] = mapped_column(String(200))
    #: The token of the run that holds it, new at every claim (a uuid's hex): each write
    #: of a run checks it, so a run whose job was taken over writes nothing more.
    claim: Mapped[str | None] = mapped_column(String(32))


class JobIterationRecord(Base):
    """Metrics of one learning iteration (one execution) and its decimated trajectory."""

    __tablename__ = "job_iterations"
    __table_args__ = (UniqueConstraint("job_id", "iteration"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), index=True)
    #: 0-based index of the execution within its job.
    iteration: Mapped[int]
    #: Which query of an expand job (0 for learn jobs) and the execution's index within it.
    query_index: Mapped[int] = mapped_column(default=0)
    query_iteration: Mapped[int] = mapped_column(default=0)
    # The metric columns: db.iteration.IterationMetrics, field for field (a test holds them).
    e_p: Mapped[float] = mapped_column(Double)
    mean_error_m: Mapped[float] = mapped_column(Double)
    max_error_m: Mapped[float] = mapped_column(Double)
    final_error_m: Mapped[float] = mapped_column(Double)
    peak_torque_nm: Mapped[float] = mapped_column(Double)
    #: Largest net contact force with the scene during the execution [N] (0: no contact).
    peak_contact_force_n: Mapped[float] = mapped_column(Double, default=0.0)
    #: TP weights after this iteration's update, Shape (M, N) [N m].
    tp_w: Mapped[list[list[float]] | None] = mapped_column(NULLABLE_JSON)
    #: Decimated executed motion: ``db.iteration.IterationTrajectory.to_dict()``.
    trajectory: Mapped[dict[str, Any] | None] = mapped_column(NULLABLE_JSON)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class ApiKeyRecord(Base):
    """An API key. Only its argon2 hash is stored; the key itself is shown once."""

    __tablename__ = "api_keys"
    __table_args__ = (_one_of("role", Role), {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(100), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    #: The key's public lookup part ("cmpdb_<prefix>_<secret>"): finds the row to verify
    #: without hashing against every stored key.
    prefix: Mapped[str] = mapped_column(String(16), unique=True)
    #: argon2 PHC string of the whole key.
    key_hash: Mapped[str] = mapped_column(String(255))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    created_by: Mapped[str] = mapped_column(String(200))
    revoked_at: Mapped[datetime | None]


class AuditRecord(Base):
    """Who did what, when: key management and deletes (an admin lists them)."""

    __tablename__ = "audit_events"
    __table_args__ = (Index("ix_audit_events_at", "at"), {"sqlite_autoincrement": True})

    id: Mapped[int] = mapped_column(primary_key=True)
    at: Mapped[datetime] = mapped_column(default=utcnow)
    #: "key:<name>" for a request with a key, "local" for open loopback mode,
    #: "cli:<os user>" for the cmpdb command.
    actor: Mapped[str] = mapped_column(String(200))
    #: e.g. "key.create", "key.revoke", "cmp.delete".
    action: Mapped[str] = mapped_column(String(64))
    target: Mapped[str] = mapped_column(String(200))
    detail: Mapped[dict[str, Any]] = mapped_column(default=dict)


# The hardware jobs' table lives in its own module; importing it here registers it.
from db.hardware_models import HardwareSessionRecord  # noqa: E402

__all__ = [
    "NULLABLE_JSON",
    "ApiKeyRecord",
    "AuditRecord",
    "CmpRecord",
    "CmpStatus",
    "HardwareSessionRecord",
    "JobIterationRecord",
    "JobRecord",
    "JobStatus",
    "Provenance",
    "RobotRecord",
    "RobotSource",
    "Role",
]
