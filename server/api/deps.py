"""FastAPI dependencies as ``Annotated`` aliases: sessions and the robot catalog.

Routes commit explicitly (``session.commit()``) once everything has succeeded; the session
is closed, and so rolled back, on any error: a failed request changes nothing.

The dependencies are ``async``: FastAPI runs a sync dependency in the thread pool, one hop
per dependency and request, while these only read app state or create a session object
(which connects lazily, inside the route's own thread).
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from db.engine import Database
from server.api.cache import PublicJsonCache
from server.api.catalog import RobotCatalog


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
