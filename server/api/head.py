"""HEAD on every GET route (RFC 9110, 9.3.2): the GET's status and headers, no body.

FastAPI registers a ``@router.get`` route for GET alone, so HEAD was a 405 everywhere,
``/health`` included, which load balancers and ``curl -I`` probe with.
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class HeadAsGetMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] != "HEAD":
            await self.app(scope, receive, send)
            return
        finished = False

        async def headers_only(message: Message) -> None:
            nonlocal finished
            if finished:  # a streamed GET goes on until the client leaves: nothing to send
                return
            if message["type"] == "http.response.body":
                finished = True
                message = {"type": "http.response.body", "body": b"", "more_body": False}
            await send(message)

        await self.app({**scope, "method": "GET"}, receive, headers_only)
