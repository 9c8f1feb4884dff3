"""Engines and sessions for SQLite (embedded default) and PostgreSQL (team mode).

SQLite: WAL (readers never block the writer), foreign keys on, a busy timeout, and
transactions begun by us instead of by the sqlite3 driver. Write sessions start with
``BEGIN IMMEDIATE`` so a read-then-write transaction takes the write lock first: a
deferred transaction that read a snapshot cannot upgrade after another process committed
(SQLITE_BUSY_SNAPSHOT, which no busy timeout waits out), so two processes writing one file
would otherwise lose requests.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event, make_url
from sqlalchemy.orm import Session, sessionmaker

from db.sqlite_guard import SqliteFiles
from server.database_url import unencoded_credentials
from server.extras import needs

#: How long a SQLite connection waits for another writer's lock [ms].
SQLITE_BUSY_TIMEOUT_MS = 30_000
#: SQLite connections kept open: as many as the API's worker threads (anyio's default of
#: 40) can hold at once. With SQLAlchemy's default of 5 (+10 overflow), 50 concurrent
#: clients made threads open and close a connection per request, PRAGMAs included, or wait
#: for one. An idle SQLite connection costs a file handle and its page cache only.
SQLITE_POOL_SIZE = 40
_BEGIN_OPTION = "cmpdb_sqlite_begin"
#: PostgreSQL: seconds to open a connection, and to wait for one of the pool.
PG_CONNECT_TIMEOUT_S = 5
PG_POOL_TIMEOUT_S = 10

#: NaN/Inf are not JSON; refusing them here is the last guard before a row is written.
json_serializer = functools.partial(json.dumps, allow_nan=False, separators=(",", ":"))


def make_engine(url: str, **kwargs: Any) -> Engine:
    """An engine for ``url`` with this project's connection settings."""
    if unencoded_credentials(url):  # else the driver's error shows part of the password
        raise ValueError(
            "the database URL's user name or password holds an unencoded '@', '/', '?' or "
            "'#': percent-encode them (%40, %2F, %3F, %23)"
        )
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        with needs("team", f"the database URL {parsed.drivername}://..."):  # its driver
            # fail fast when the server is down: a request (or /ready) waited 30 s for the
            # pool (its default timeout) before it could say so
            defaults: dict[str, Any] = {"pool_timeout": PG_POOL_TIMEOUT_S}
            if parsed.get_backend_name() == "postgresql":
                defaults["connect_args"] = {"connect_timeout": PG_CONNECT_TIMEOUT_S}
            return create_engine(
                url, json_serializer=json_serializer, pool_pre_ping=True, **(defaults | kwargs)
            )
    files = None
    if parsed.database and parsed.database != ":memory:":
        Path(parsed.database).parent.mkdir(parents=True, exist_ok=True)
        kwargs = {"pool_size": SQLITE_POOL_SIZE} | kwargs
        files = SqliteFiles(str(Path(parsed.database).absolute()))
    engine = create_engine(
        url,
        json_serializer=json_serializer,
        connect_args={"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000, "check_same_thread": False},
        **kwargs,
    )
    event.listen(engine, "connect", _sqlite_on_connect)
    event.listen(engine, "begin", functools.partial(_sqlite_on_begin, files))
    return engine


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # the driver never begins; _sqlite_on_begin does
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    # FULL syncs the WAL on every commit: a committed CMP survives a power cut.
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.close()


def _sqlite_on_begin(files: SqliteFiles | None, connection: Any) -> None:
    mode = connection.get_execution_options().get(_BEGIN_OPTION, "DEFERRED")
    if files is not None:  # a file that became unwritable: a 503, not SQLite's SIGBUS
        files.check(write=mode != "DEFERRED")
    # Straight to the driver: BEGIN returns no rows, and SQLAlchemy's execution path (events,
    # a cursor result) cost a third of a cached read's time under load.
    connection.connection.dbapi_connection.execute(f"BEGIN {mode}")


@dataclass(frozen=True)
class Database:
    """An engine and its two session factories: ``read`` (plain BEGIN) and ``write``."""

    engine: Engine
    read: sessionmaker[Session]
    write: sessionmaker[Session]

    @classmethod
    def connect(cls, url: str, **kwargs: Any) -> Database:
        engine = make_engine(url, **kwargs)
        write_engine = engine.execution_options(**{_BEGIN_OPTION: "IMMEDIATE"})
        return cls(
            engine=engine,
            read=sessionmaker(engine, expire_on_commit=False),
            write=sessionmaker(write_engine, expire_on_commit=False),
        )

    @property
    def backend(self) -> str:
        """ "sqlite" or "postgresql"."""
        return self.engine.dialect.name

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """A write session committed on success and rolled back on any error."""
        with self.write.begin() as session:
            yield session

    def close(self) -> None:
        self.engine.dispose()
