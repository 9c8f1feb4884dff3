"""FastAPI dependencies as ``Annotated`` aliases: sessions and the robot catalog.

Routes commit explicitly (``session.commit()``) once everything has succeeded; the session
is closed, and so rolled back, on any error: a failed request changes nothing.

The dependencies are ``async``: FastAPI runs a sync dependency in the thread pool, one hop
per dependency and request, while these only read app state or create a session object
(which connects lazily, inside the route's own thread).
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from typing import Annotated, ParamSpec, TypeVar

from fastapi import Depends, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from server.api.cache import PublicJsonCache
from server.api.catalog import RobotCatalog

P = ParamSpec("P")
T = TypeVar("T")


async def on_database(
    database: Database, read: Callable[P, T], *args: P.args, **kwargs: P.kwargs
) -> T:
    """Run the short read ``read(*args, **kwargs)``: inline on SQLite, else in a thread.

    For the hot cached reads (GET /cmps, GET /cmps/{id}). An SQLite read on a pooled
    connection takes tens of microseconds and WAL readers never wait for a writer, while
    handing it to a worker thread and back cost more than the read itself (0.3-0.5 ms of
    CPU per request under 50 concurrent clients). A PostgreSQL read is a network round
    trip: it must not hold the event loop, so it goes to the thread pool.
    """
    if database.backend == "sqlite":
        return read(*args, **kwargs)
    return await run_in_threadpool(read, *args, **kwargs)


async def get_database(request: Request) -> Database:
    database: Database = request.app.state.db
    return database


async def get_session(request: Request) -> AsyncIterator[Session]:
    """A write session (SQLite: BEGIN IMMEDIATE, so read-then-write never hits a stale
    snapshot)."""
    database: Database = request.app.state.db
    with database.write() as session:
        yield session


async def get_read_session(request: Request) -> AsyncIterator[Session]:
    database: Database = request.app.state.db
    with database.read() as session:
        yield session


async def get_cache(request: Request) -> PublicJsonCache:
    cache: PublicJsonCache = request.app.state.cmp_cache
    return cache


async def get_catalog(request: Request) -> RobotCatalog:
    catalog: RobotCatalog = request.app.state.robots
    return catalog


DatabaseDep = Annotated[Database, Depends(get_database)]
SessionDep = Annotated[Session, Depends(get_session)]
ReadSessionDep = Annotated[Session, Depends(get_read_session)]
CatalogDep = Annotated[RobotCatalog, Depends(get_catalog)]
CacheDep = Annotated[PublicJsonCache, Depends(get_cache)]
