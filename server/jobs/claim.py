"""One run of a job: the claim it holds, and its transactions, fenced and retried.

Every write a run makes goes through :meth:`JobRun.write`: the transaction first proves
the run still holds the job (``db.repository.job_claims.hold_claim``), so a run that was
taken over writes nothing more and raises ``JobSupersededError`` instead. A transient
database fault (``db.transient``) tries the whole transaction again, a few times; if it
outlasts them, the run ends its job ``interrupted`` (``server.jobs.execute``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

from sqlalchemy.orm import Session

from db.engine import Database
from db.repository.job_claims import cancel_requested_of_run, hold_claim
from db.repository.jobs import claim_job
from db.transient import retry_transient

T = TypeVar("T")


@dataclass(frozen=True)
class JobRun:
    """Job ``job_id`` as held by this run, under ``claim``."""

    database: Database
    job_id: int
    claim: str

    @classmethod
    def start(cls, database: Database, job_id: int, worker: str) -> JobRun | None:
        """A new run of queued job ``job_id`` on ``worker``; None if another took it."""

        def take() -> str | None:
            with database.transaction() as session:
                return claim_job(session, job_id=job_id, worker=worker)

        claim = retry_transient(take, what=f"job {job_id}: claim")
        return None if claim is None else cls(database, job_id, claim)

    def write(self, work: Callable[[Session], T]) -> T:
        """``work(session)`` in a transaction that holds the job (JobSupersededError if it
        no longer does), committed; tried again after a transient fault."""

        def attempt() -> T:
            with self.database.transaction() as session:
                hold_claim(session, job_id=self.job_id, claim=self.claim)
                return work(session)

        return retry_transient(attempt, what=f"job {self.job_id}")

    def read(self, work: Callable[[Session], T]) -> T:
        """``work(session)`` in a read transaction, tried again after a transient fault."""

        def attempt() -> T:
            with self.database.read() as session:
                return work(session)

        return retry_transient(attempt, what=f"job {self.job_id}")

    def cancel_requested(self) -> bool:
        """The job's cancel flag; JobSupersededError if this run no longer holds it."""
        return self.read(
            lambda session: cancel_requested_of_run(session, job_id=self.job_id, claim=self.claim)
        )
