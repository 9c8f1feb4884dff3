"""The table of hardware jobs (issue 24): which robot client holds each one, and what the
service keeps between its executions."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from db.base import Base

#: None is SQL NULL, as db.models.NULLABLE_JSON (not imported: db.models imports this).
_NULLABLE_JSON = JSON(none_as_null=True)


class HardwareSessionRecord(Base):
    """One hardware job's robot side. ``next_sequence``: the sequence number (0-based) the
    next execution's log must carry, which is also its iteration row's index."""

    __tablename__ = "hardware_sessions"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    #: "on_robot" (eq. 10-13 in the robot's runtime) or "between_executions".
    mode: Mapped[str] = mapped_column(String(32))
    #: sha256 of the claim token the client got; None while no client holds the job.
    claim_sha256: Mapped[str | None] = mapped_column(String(64))
    #: "<key name>/<client name>" of the client that holds (or last held) the job.
    client: Mapped[str | None] = mapped_column(String(300))
    claimed_at: Mapped[datetime | None]
    #: The last request of the client: the timeout of a silent robot counts from it.
    last_seen_at: Mapped[datetime | None]
    next_sequence: Mapped[int] = mapped_column(default=0)
    #: Whether the next execution learns (False: its TP is executed with fixed weights).
    learn_next: Mapped[bool] = mapped_column(default=True)
    #: The TP weights the next execution starts from, Shape (M, N) [N m].
    w: Mapped[list[list[float]]]
    #: Between executions: eq. 11's covariance per basis, Shape (N,); None on the robot.
    covariance: Mapped[list[float] | None] = mapped_column(_NULLABLE_JSON)
    #: sha256 of the last stored log and the reply to it: a retried POST gets it again.
    last_digest: Mapped[str | None] = mapped_column(String(64))
    last_reply: Mapped[dict[str, Any] | None] = mapped_column(_NULLABLE_JSON)
