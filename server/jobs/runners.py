"""Pick the job runner from the settings; every runner has start / submit / abort / close /
ready (the ``JobRunner`` Protocol, tests/jobs/test_runners.py holds each runner to it)."""

from __future__ import annotations

from typing import Protocol

from db.engine import Database
from server.settings import Settings


class JobRunner(Protocol):
    def start(self, database: Database) -> list[int]: ...

    def submit(self, job_id: int) -> object:
        """Run job ``job_id`` (its row is committed); an ``int`` returned is the job's id in
        the runner's own queue, which the API keeps in the job's params for ``abort``.
        Raises (JobRunnerUnavailableError, or its queue's own error) if it cannot."""
        ...

    def abort(self, queue_id: int) -> None:
        """Stop the job that ``submit`` queued as ``queue_id``, on top of its cancel flag
        (which stops it on every runner: this is for a queue that holds jobs of its own)."""
        ...

    def close(self) -> None: ...

    def ready(self) -> tuple[bool, str]:
        """Whether jobs submitted now will run, and why (for GET /ready)."""
        ...


class NoRunner:
    """Jobs stay queued (for tests, or an API replica whose workers run elsewhere)."""

    def start(self, database: Database) -> list[int]:
        return []

    def submit(self, job_id: int) -> None:
        return None

    def abort(self, queue_id: int) -> None:
        """Nothing to abort: no job runs here, and submit gave out no queue ids."""
        return None

    def close(self) -> None:
        return None

    def ready(self) -> tuple[bool, str]:
        return True, "no runner here: jobs stay queued for workers elsewhere"


def make_runner(settings: Settings) -> JobRunner:
    if settings.job_runner == "embedded":
        from server.jobs.embedded import EmbeddedRunner

        return EmbeddedRunner(
            settings.database_url,
            workers=settings.job_workers,
            nice=settings.job_nice,
            log_level=settings.log_level,
            log_json=settings.log_json,
        )
    if settings.job_runner == "procrastinate":
        from server.jobs.distributed import ProcrastinateRunner

        return ProcrastinateRunner(settings.database_url)
    return NoRunner()
