"""Pick the job runner from the settings; every runner has start / submit / close."""

from __future__ import annotations

from typing import Protocol

from db.engine import Database
from server.settings import Settings


class JobRunner(Protocol):
    def start(self, database: Database) -> list[int]: ...

    def submit(self, job_id: int) -> object: ...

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
