"""Database faults that the same transaction, tried again, can outlast, and the retry.

Transient: a lost connection (the server restarted, ``pg_terminate_backend``, a dropped
network link), a serialization failure or deadlock (PostgreSQL), a SQLite file locked by
another writer past the busy timeout. Not transient: an unwritable SQLite file (an
operator must act: ``DatabaseNotWritableError``), constraint violations, bad SQL.
"""

from __future__ import annotations

import logging
import sqlite3
import time
from collections.abc import Callable
from typing import TypeVar

from sqlalchemy.exc import DBAPIError

from db.errors import DatabaseNotWritableError

log = logging.getLogger(__name__)
T = TypeVar("T")

#: Tries of one transaction, and the pause after the first failure, doubling after each
#: [s]: 0.1 + 0.2 + 0.4 + 0.8 = 1.5 s in all, enough for a pool to reconnect or a
#: serialization conflict to clear, short enough that a job still stops promptly.
ATTEMPTS = 5
BACKOFF_S = 0.1
#: SQLSTATEs: serialization_failure, deadlock_detected, admin_shutdown, crash_shutdown,
#: cannot_connect_now; and class 08, connection exceptions.
_TRANSIENT_SQLSTATES = frozenset({"40001", "40P01", "57P01", "57P02", "57P03"})
_SQLITE_BUSY = ("database is locked", "database is busy", "database table is locked")


def is_transient(exc: BaseException) -> bool:
    """Whether ``exc`` (as SQLAlchemy raises it) may pass if the transaction is tried again."""
    if isinstance(exc, DatabaseNotWritableError) or not isinstance(exc, DBAPIError):
        return False
    if exc.connection_invalidated:  # SQLAlchemy's own verdict: the connection is gone
        return True
    orig = exc.orig
    sqlstate = getattr(orig, "sqlstate", None)
    if isinstance(sqlstate, str):
        return sqlstate in _TRANSIENT_SQLSTATES or sqlstate.startswith("08")
    if isinstance(orig, sqlite3.OperationalError):
        return any(text in str(orig).lower() for text in _SQLITE_BUSY)
    # psycopg's OperationalError without a SQLSTATE is the client's own: no connection
    return type(orig).__module__.startswith("psycopg") and type(orig).__name__ == (
        "OperationalError"
    )


def retry_transient(
    work: Callable[[], T],
    *,
    what: str,
    attempts: int | None = None,
    backoff_s: float | None = None,
) -> T:
    """``work()`` (one whole transaction), tried again after a transient fault, at most
    ``attempts`` times (ATTEMPTS); the last fault is raised. Any other error at once."""
    attempts = ATTEMPTS if attempts is None else attempts
    delay_s = BACKOFF_S if backoff_s is None else backoff_s
    for attempt in range(1, attempts + 1):
        try:
            return work()
        except DBAPIError as exc:
            if attempt == attempts or not is_transient(exc):
                raise
            log.warning(
                "%s: transient database fault (%s); try %d of %d in %.2f s",
                what, describe_fault(exc), attempt + 1, attempts, delay_s,
            )  # fmt: skip
        time.sleep(delay_s)
        delay_s *= 2
    raise AssertionError("unreachable")  # the loop returns or raises


def describe_fault(exc: BaseException) -> str:
    """The driver's error in one line (SQLAlchemy's text adds the statement and a link)."""
    orig = getattr(exc, "orig", None) or exc
    first = str(orig).strip().splitlines()[0] if str(orig).strip() else ""
    return f"{type(orig).__name__}: {first}" if first else type(orig).__name__
