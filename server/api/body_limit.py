"""Refuse request bodies above ``Settings.max_body_bytes`` with 413 before they are parsed.

A pure ASGI middleware: it checks Content-Length up front and also counts the bytes
actually received, so a chunked upload or a lying header cannot get past the limit.

Not FastAPI's ``max_body_size`` (0.168): for a declared Content-Length over the limit,
Starlette's limiter replaces whatever response the app starts, our problem+json included,
with a text/plain "Content Too Large", sent outside the CORS and request-id middleware.
"""

from __future__ import annotations

import json
from typing import Any

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.api.errors import PROBLEM_MEDIA_TYPE
from server.api.schemas.common import ProblemType


class BodyLimitMiddleware:
    """``max_body_bytes`` for every request; ``larger``: (method, path) -> its own limit
    (POST /api/v1/robots carries a robot's meshes)."""

    def __init__(
        self,
        app: ASGIApp,
        *,
        max_body_bytes: int,
        larger: dict[tuple[str, str], int] | None = None,
    ) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.larger = dict(larger or {})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.larger.get(
            (scope.get("method", ""), scope.get("path", "")), self.max_body_bytes
        )
        declared = _content_length(scope)
        if declared is not None and declared > limit:
            await _send_413(scope, send, limit)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    # Raised inside the route's body parsing: FastAPI re-raises HTTPException
                    # and the problem handlers turn it into a 413.
                    raise HTTPException(413, _detail(limit))
            return message

        await self.app(scope, limited_receive, send)


def _content_length(scope: Scope) -> int | None:
    for name, value in scope["headers"]:
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None
    return None


def _detail(limit: int) -> str:
    return f"request body larger than {limit} bytes (Settings.max_body_bytes, max_model_bytes)"


async def _send_413(scope: Scope, send: Send, limit: int) -> None:
    body: dict[str, Any] = {
        "type": ProblemType.PAYLOAD_TOO_LARGE.value,
        "title": "Content Too Large",
        "status": 413,
        "detail": _detail(limit),
        "instance": scope.get("path", ""),
    }
    payload = json.dumps(body).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 413,
            "headers": [
                (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                (b"content-length", str(len(payload)).encode()),
                (b"connection", b"close"),
            ],
        }
    )
    await send({"type": "http.response.body", "body": payload})
