"""A request id on every request and on every log line written while serving it; each
request is also counted and timed for GET /metrics, by its route template.

The id comes from the client's ``X-Request-ID`` (a short token) or is made here; it goes back
in the response's ``X-Request-ID`` and ends the request with one log line: method, path,
status and time.
"""

from __future__ import annotations

import itertools
import logging
import re
import secrets
import time

from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.api.errors import unexpected_error
from server.api.metrics import Metrics
from server.logs import request_id

log = logging.getLogger("cmpdb.request")
HEADER = b"x-request-id"
#: A client's id is kept only if it is a short plain token (it ends up in log lines).
_TOKEN = re.compile(rb"^[A-Za-z0-9._-]{1,64}$")
#: Made ids: 8 random hex digits per process, then a counter (16 hex digits in all). Unique
#: across processes and restarts like a random id, without uuid4's os.urandom per request.
_PROCESS_PREFIX = secrets.token_hex(4)
_counter = itertools.count()


def new_request_id() -> str:
    return f"{_PROCESS_PREFIX}{next(_counter) & 0xFFFFFFFF:08x}"


#: Where the API's routers are included; FastAPI's matched route carries its path within
#: the router (/cmps/{cmp_id}), so the prefix is put back for the metric's label.
API_PREFIX = "/api/v1"


def route_template(scope: Scope) -> str:
    """The matched route's template, /api/v1/cmps/{cmp_id}, or "unmatched" (a 404)."""
    template = getattr(scope.get("route"), "path", None)
    if template is None:
        return "unmatched"
    if scope["path"].startswith(API_PREFIX + "/") and not template.startswith(API_PREFIX):
        return API_PREFIX + template
    return str(template)


class RequestIdMiddleware:
    def __init__(self, app: ASGIApp, *, metrics: Metrics | None = None) -> None:
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = dict(scope["headers"]).get(HEADER, b"")
        rid = given.decode() if _TOKEN.match(given) else new_request_id()
        token = request_id.set(rid)
        # for the 500 handler, which Starlette runs outside this middleware (after the reset)
        scope.setdefault("state", {})["request_id"] = rid
        status = 500
        # Two names, never one: a flag that reused the clock's name timed every request
        # from the machine's boot (issue 28).
        started_s = time.perf_counter()
        responding = False

        async def send_with_id(message: Message) -> None:
            nonlocal status, responding
            if message["type"] == "http.response.start":
                status, responding = int(message["status"]), True
                message["headers"] = [*message.get("headers", []), (HEADER, rid.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        except Exception as exc:
            if responding:  # mid-response: nothing else can be sent
                raise
            # Answered here rather than by Starlette's outermost handler, which re-raises
            # after it: uvicorn then logged a second traceback and closed the connection,
            # so a keep-alive client's next request failed too.
            response = await unexpected_error(Request(scope), exc)
            await response(scope, receive, send_with_id)
        finally:
            elapsed_s = time.perf_counter() - started_s
            log.info("%s %s %d %.1f ms", scope["method"], scope["path"], status, elapsed_s * 1e3)
            if self.metrics is not None:
                self.metrics.observe(scope["method"], route_template(scope), status, elapsed_s)
            request_id.reset(token)
