"""Who may call what: API keys as ``Authorization: Bearer`` and their roles.

Every route names the least role it needs (``Reader``, ``Writer``, ``Admin`` dependencies).
Without a valid key the answer is 401, with a key of too small a role 403, both as
problem+json. In open loopback mode (no keys, see :mod:`server.access`) every request is
``LOCAL``, an admin, and the Authorization header is not read.

Browsers cannot send a header when they open the viewer or an EventSource, so a key may also
come as the ``cmpdb_key`` cookie (set by ``GET /viewer/?key=...``), and only for GET and
HEAD: a cookie travels with cross-site requests too, and those must not write.
"""

from __future__ import annotations

import asyncio
import hashlib
from collections.abc import Awaitable, Callable, Hashable
from functools import cache, partial
from typing import Annotated, Any, TypeVar, cast

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from db.models import Role
from server.access import LOCAL, KeyStore, Principal
from server.api.schemas.common import problem_responses

T = TypeVar("T")
KEY_COOKIE = "cmpdb_key"
_SAFE_METHODS = frozenset({"GET", "HEAD"})
#: In the OpenAPI as the "HTTPBearer" security scheme; errors are ours, not its own.
bearer = HTTPBearer(auto_error=False, description="An API key from `cmpdb keys create`.")


class NotAuthenticated(HTTPException):
    def __init__(self, detail: str) -> None:
        super().__init__(401, detail, headers={"WWW-Authenticate": 'Bearer realm="cmpdb"'})


async def principal_of(connection: HTTPConnection, key: str | None) -> Principal:
    """Who presents ``key`` on ``connection`` (LOCAL in open mode); raises 401."""
    store: KeyStore = connection.app.state.keys
    required = store.required_cached()  # most requests: no thread hop, no I/O
    if required is None:
        required = await _shared(connection, "keys required", store.required)
    if not required:
        return LOCAL
    if not key:
        raise NotAuthenticated(
            "this service needs an API key: send 'Authorization: Bearer <key>' "
            "(an admin makes keys with `cmpdb keys create --role reader --name NAME`)"
        )
    principal = store.cached(key)
    if principal is None:
        digest = hashlib.sha256(key.encode()).digest()  # the key itself is not kept around
        principal = await _shared(connection, digest, partial(store.authenticate, key))
    if principal is None:
        raise NotAuthenticated("the API key is not valid (unknown, mistyped or revoked)")
    return principal


async def _shared(connection: HTTPConnection, key: Hashable, call: Callable[[], T]) -> T:
    """``call()`` in a worker thread, once for all the requests that ask for ``key`` while it
    runs: they all take its answer (never an older one).

    Every RECHECK_S the cached key count and each verified key expire for every request at
    once; each then read the database in a thread of its own (up to one per client, 50 in
    the load benchmark), all waiting for the GIL behind the event loop.
    """
    state = connection.app.state
    flights: dict[Hashable, asyncio.Future[Any]] | None = getattr(state, "auth_flights", None)
    if flights is None:
        flights = state.auth_flights = {}
    running = flights.get(key)
    if running is None:
        running = flights[key] = asyncio.ensure_future(run_in_threadpool(call))
        running.add_done_callback(lambda _: flights.pop(key, None))
    return cast(T, await asyncio.shield(running))


async def get_principal(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> Principal:
    key = credentials.credentials if credentials is not None else None
    if key is None and request.method in _SAFE_METHODS:
        key = request.cookies.get(KEY_COOKIE)
    return await principal_of(request, key)


def forbid_unless(principal: Principal, role: Role, what: str) -> None:
    """403 unless ``principal`` has ``role``; ``what`` names the operation."""
    if not principal.may(role):
        raise HTTPException(
            403,
            f"{what} needs the {role.value} role; key {principal.name!r} has "
            f"{principal.role.value}",
        )


@cache  # one callable per role: FastAPI then resolves it once per request
def require(role: Role) -> Callable[..., Awaitable[Principal]]:
    async def dependency(
        request: Request, principal: Annotated[Principal, Depends(get_principal)]
    ) -> Principal:
        forbid_unless(principal, role, f"{request.method} {request.url.path}")
        return principal

    dependency.__name__ = f"require_{role.value}"
    return dependency


Reader = Annotated[Principal, Depends(require(Role.READER))]
Writer = Annotated[Principal, Depends(require(Role.WRITER))]
Admin = Annotated[Principal, Depends(require(Role.ADMIN))]
#: For ``include_router(..., dependencies=READ_ACCESS, responses=AUTH_RESPONSES)``.
READ_ACCESS = [Depends(require(Role.READER))]
WRITE_ACCESS = [Depends(require(Role.WRITER))]
AUTH_RESPONSES = problem_responses(401, 403)
