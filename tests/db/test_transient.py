"""Which database faults a retry can outlast (db.transient), and the bounded retry itself."""

from __future__ import annotations

import sqlite3

import psycopg
import psycopg.errors
import pytest
from sqlalchemy.exc import DBAPIError, IntegrityError, OperationalError

from db import transient
from db.errors import DatabaseNotWritableError
from db.transient import is_transient, retry_transient


def _wrapped(orig: Exception, *, invalidated: bool = False) -> DBAPIError:
    """``orig`` as SQLAlchemy raises it from a statement."""
    return DBAPIError.instance(
        "UPDATE jobs", {}, orig, Exception, connection_invalidated=invalidated
    )


@pytest.mark.parametrize(
    ("orig", "expected"),
    [
        (psycopg.errors.AdminShutdown("terminating connection"), True),  # pg_terminate_backend
        (psycopg.errors.SerializationFailure("could not serialize access"), True),  # 40001
        (psycopg.errors.DeadlockDetected("deadlock detected"), True),
        (psycopg.OperationalError("server closed the connection unexpectedly"), True),
        (sqlite3.OperationalError("database is locked"), True),
        (psycopg.errors.UniqueViolation("duplicate key"), False),
        (psycopg.errors.UndefinedTable("relation does not exist"), False),
        (sqlite3.OperationalError("no such table: jobs"), False),
        (sqlite3.IntegrityError("UNIQUE constraint failed"), False),
    ],
    ids=lambda value: type(value).__name__ if isinstance(value, Exception) else str(value),
)
def test_transient_faults_are_told_from_the_others(orig: Exception, expected: bool) -> None:
    assert is_transient(_wrapped(orig)) is expected


def test_what_sqlalchemy_calls_a_lost_connection_is_transient() -> None:
    error = _wrapped(sqlite3.OperationalError("disk I/O error"), invalidated=True)
    assert isinstance(error, OperationalError) and is_transient(error)
    assert not is_transient(DatabaseNotWritableError("/x.sqlite3"))  # an operator must act
    assert not is_transient(ValueError("not a database error"))


class _Flaky:
    """A transaction that fails with ``error`` the first ``failures`` times."""

    def __init__(self, failures: int, error: Exception) -> None:
        self.failures, self.error, self.calls = failures, error, 0

    def __call__(self) -> str:
        self.calls += 1
        if self.calls <= self.failures:
            raise self.error
        return "committed"


@pytest.fixture(autouse=True)
def _quick_backoff(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(transient, "BACKOFF_S", 0.001)


def test_a_transient_fault_is_retried_until_the_transaction_goes_through() -> None:
    work = _Flaky(transient.ATTEMPTS - 1, _wrapped(sqlite3.OperationalError("database is locked")))
    assert retry_transient(work, what="test") == "committed"
    assert work.calls == transient.ATTEMPTS


def test_a_persistent_fault_is_raised_after_a_bounded_number_of_tries() -> None:
    work = _Flaky(100, _wrapped(psycopg.errors.AdminShutdown("terminating connection")))
    with pytest.raises(OperationalError, match="terminating connection"):
        retry_transient(work, what="test")
    assert work.calls == transient.ATTEMPTS == 5


def test_any_other_error_is_raised_at_once() -> None:
    work = _Flaky(1, _wrapped(psycopg.errors.UniqueViolation("duplicate key")))
    with pytest.raises(IntegrityError):
        retry_transient(work, what="test")
    assert work.calls == 1
