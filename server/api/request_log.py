"""A request id on every request and on every log line written while serving it.

The id comes from the client's ``X-Request-ID`` (a short token) or is made here; it goes back
in the response's ``X-Request-ID`` and ends the request with one log line: method, path,
status and time.
"""

from __future__ import annotations

import logging
import re
import time
import uuid

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.logs import request_id

log = logging.getLogger("cmpdb.request")
HEADER = b"x-request-id"
#: A client's id is kept only if it is a short plain token (it ends up in log lines).
_TOKEN = re.compile(rb"^[A-Za-z0-9._-]{1,64}$")


class RequestIdMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        given = dict(scope["headers"]).get(HEADER, b"")
        rid = given.decode() if _TOKEN.match(given) else uuid.uuid4().hex[:16]
        token = request_id.set(rid)
        status = 500
        started = time.perf_counter()

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                message["headers"] = [*message.get("headers", []), (HEADER, rid.encode())]
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            elapsed_ms = (time.perf_counter() - started) * 1e3
            log.info("%s %s %d %.1f ms", scope["method"], scope["path"], status, elapsed_ms)
            request_id.reset(token)
