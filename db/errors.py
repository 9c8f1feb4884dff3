"""Errors of the repository layer (bad input itself raises the core's InvalidInputError)."""

from __future__ import annotations

import sqlite3

from sqlalchemy.exc import OperationalError


class RecordNotFoundError(LookupError):
    """No row of ``kind`` has the key ``key``."""

    def __init__(self, kind: str, key: object) -> None:
        super().__init__(f"{kind} {key!r} not found")
        self.kind = kind
        self.key = key


class StaleVersionError(Exception):
    """An update named a version older than the row's: someone else changed it first."""

    def __init__(self, kind: str, key: object, *, expected: int, actual: int | None) -> None:
        now = "a newer version" if actual is None else f"version {actual}"
        super().__init__(f"{kind} {key!r} is at {now}; the request was based on version {expected}")
        self.kind = kind
        self.key = key
        self.expected = expected
        self.actual = actual


class DuplicateNameError(Exception):
    """A row of ``kind`` named ``name`` exists already (names are unique)."""

    def __init__(self, kind: str, name: str) -> None:
        super().__init__(f"{kind} {name!r} exists already; pick another name")
        self.kind = kind
        self.name = name


class DatabaseNotWritableError(OperationalError):
    """A file of the SQLite database can no longer be written (made read-only or immutable,
    or its file system remounted read-only). An OperationalError, so that the API answers it
    as it answers a database that is down: 503, ``/problems/unavailable``."""

    def __init__(self, path: str) -> None:
        message = (
            f"{path} is not writable (a read-only or immutable file, or a read-only file "
            "system): transactions are refused until it is writable again"
        )
        super().__init__("BEGIN", None, sqlite3.OperationalError(message))
        self.path = path


class JobSupersededError(Exception):
    """A run of a job no longer holds it: the job was taken over (claimed again by another
    run), cancelled or finished by someone else. The run must stop and write nothing more."""

    def __init__(self, job_id: int, status: str | None) -> None:
        now = "deleted" if status is None else f"{status}, under another claim or none"
        super().__init__(f"job {job_id} is no longer this run's (it is {now})")
        self.job_id = job_id
        self.status = status
