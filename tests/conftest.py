"""Shared fixtures (append-only): the CMP database on SQLite and on PostgreSQL.

``db_url`` is parametrized over both backends, so every test that uses it (directly or via
``database`` / ``api``) runs twice. PostgreSQL: the server at 127.0.0.1:5432 (or the admin
URL in CMPDB_TEST_POSTGRES_URL); each test session creates and drops its own throwaway
database. When it cannot be reached the PostgreSQL half is skipped, or fails when CI=true.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy import text

from db.base import Base
from db.engine import Database
from db.migrate import upgrade

BACKENDS = ["sqlite", "postgresql"]
_PG_CANDIDATES = [
    "postgresql+psycopg://root@127.0.0.1:5432/test",
    "postgresql+psycopg://postgres@127.0.0.1:5432/test",
]


def postgres_admin_url() -> str | None:
    """A reachable PostgreSQL URL with CREATEDB rights, or None."""
    import psycopg

    override = os.environ.get("CMPDB_TEST_POSTGRES_URL")
    candidates = [override] if override else _PG_CANDIDATES
    for url in candidates:
        try:
            with psycopg.connect(url.replace("+psycopg", ""), connect_timeout=3):
                return url
        except psycopg.Error:
            continue
    return None


@pytest.fixture(scope="session")
def _postgres_admin() -> str:
    url = postgres_admin_url()
    if url is None:
        message = "PostgreSQL not reachable at 127.0.0.1:5432 (set CMPDB_TEST_POSTGRES_URL)"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return url


@pytest.fixture(scope="session")
def fresh_db_url(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest):
    """A factory of empty databases (no schema) on a backend: ``fresh_db_url("sqlite")``."""
    created: list[tuple[str, str]] = []

    def make(backend: str) -> str:
        if backend == "sqlite":
            return f"sqlite:///{tmp_path_factory.mktemp('db') / 'cmpdb.sqlite3'}"
        admin = request.getfixturevalue("_postgres_admin")
        name = f"cmpdb_test_{uuid.uuid4().hex[:12]}"
        _pg_admin(admin, f'CREATE DATABASE "{name}"')
        created.append((admin, name))
        return admin.rsplit("/", 1)[0] + f"/{name}"

    yield make
    for admin, name in created:
        _pg_admin(admin, f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _pg_admin(admin_url: str, statement: str) -> None:
    import psycopg

    with psycopg.connect(admin_url.replace("+psycopg", ""), autocommit=True) as connection:
        connection.execute(statement)  # type: ignore[arg-type]


@pytest.fixture(scope="session", params=BACKENDS)
def db_url(request: pytest.FixtureRequest, fresh_db_url) -> str:
    """An upgraded database on each backend, shared by the session (tables emptied per test
    by ``database``)."""
    url = fresh_db_url(request.param)
    database = Database.connect(url)
    try:
        upgrade(database.engine)
    finally:
        database.close()
    return url


@pytest.fixture(scope="session")
def _databases() -> Iterator[dict[str, Database]]:
    opened: dict[str, Database] = {}
    yield opened
    for database in opened.values():
        database.close()


@pytest.fixture
def database(db_url: str, _databases: dict[str, Database]) -> Database:
    """The backend's database with every table empty."""
    if db_url not in _databases:
        _databases[db_url] = Database.connect(db_url)
    database = _databases[db_url]
    empty_tables(database)
    return database


def empty_tables(database: Database) -> None:
    with database.engine.begin() as connection:
        for table in reversed(Base.metadata.sorted_tables):
            connection.execute(text(f"DELETE FROM {table.name}"))


_E2E = Path(__file__).resolve().parent / "e2e"


#: Markers of the long tests (pyproject's markers): their modules go first.
_LONG = ("slow", "e2e", "browser", "failover")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Everything under tests/e2e is ``e2e``, kept out of ``make test-fast`` by the marker.

    Then the modules that hold a long test move to the front, each still whole: ``make
    test``'s xdist workers take one module at a time (``--dist loadscope``, so a module's
    fixtures are built once), and the longest first keeps both busy to the end.
    """
    for item in items:
        if _E2E in item.path.parents:
            item.add_marker(pytest.mark.e2e)
        # schemathesis' parametrized items on pytest 9 share one node id (no "[...]"), and
        # xdist runs one item per id: each gets its name's, as a pytest parametrize would.
        # (test_fuzz's test_every_operation_got_its_examples fails if this stops working.)
        if item.parent is not None and not item.nodeid.endswith(item.name):
            item._id = item.parent.id.child(item.name)  # pytest's own rule for a child's id
    long_modules = {item.path for item in items if any(item.get_closest_marker(m) for m in _LONG)}
    items.sort(key=lambda item: item.path not in long_modules)  # stable: order kept within
