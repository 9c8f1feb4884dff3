"""A lean keep-alive HTTP/1.1 client for the load benchmark: asyncio streams + httptools.

Why not httpx here: on this 2-core machine an httpx.AsyncClient request costs the load
generator 1.4-1.8 ms of CPU, against 0.16-0.27 ms for a bare FastAPI route to answer it
(measured side by side). The generator, on the same cores as the service, then measures
itself. This client sends a request, lets httptools (uvicorn's C parser) read the
response, and keeps the connection; it is for loopback benchmarking only (no TLS, no
redirects, no chunked request bodies).
"""

from __future__ import annotations

import asyncio
import json
from dataclasses import dataclass, field
from typing import Any
from urllib.parse import urlsplit

import httptools


@dataclass
class WireResponse:
    status_code: int
    body: bytes

    @property
    def is_success(self) -> bool:
        return 200 <= self.status_code < 300

    def json(self) -> Any:
        return json.loads(self.body)


@dataclass
class _Reading:
    """httptools' callbacks for one response."""

    parser: httptools.HttpResponseParser | None = None
    chunks: list[bytes] = field(default_factory=list)
    keep_alive: bool = False
    done: bool = False

    def on_headers_complete(self) -> None:
        # Asked here: once the message is complete the parser has reset its flags.
        assert self.parser is not None
        self.keep_alive = self.parser.should_keep_alive()

    def on_body(self, body: bytes) -> None:
        self.chunks.append(body)

    def on_message_complete(self) -> None:
        self.done = True


class WireClient:
    """One keep-alive connection to ``base`` (http://host:port/prefix); requests in turn."""

    def __init__(self, base: str, *, timeout_s: float = 10.0) -> None:
        parts = urlsplit(base)
        self.host, self.port = parts.hostname or "127.0.0.1", parts.port or 80
        self.prefix = parts.path.rstrip("/")
        self.timeout_s = timeout_s
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def __aenter__(self) -> WireClient:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    async def aclose(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._reader = self._writer = None

    async def get(self, path: str) -> WireResponse:
        return await self.request("GET", path)

    async def post(self, path: str, *, json: Any) -> WireResponse:
        return await self.request("POST", path, body=_dumps(json))

    async def request(self, method: str, path: str, *, body: bytes = b"") -> WireResponse:
        try:
            return await asyncio.wait_for(self._exchange(method, path, body), self.timeout_s)
        except BaseException:
            await self.aclose()  # a half-read response must not leak into the next one
            raise

    async def _exchange(self, method: str, path: str, body: bytes) -> WireResponse:
        if self._writer is None:
            self._reader, self._writer = await asyncio.open_connection(self.host, self.port)
        assert self._reader is not None
        head = f"{method} {self.prefix}{path} HTTP/1.1\r\nHost: {self.host}\r\n"
        if body:
            head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        self._writer.write(head.encode() + b"\r\n" + body)
        reading = _Reading()
        parser = reading.parser = httptools.HttpResponseParser(reading)
        while not reading.done:
            data = await self._reader.read(65536)
            if not data:
                raise ConnectionError("the server closed the connection mid-response")
            parser.feed_data(data)
        if not reading.keep_alive:
            await self.aclose()
        return WireResponse(parser.get_status_code(), b"".join(reading.chunks))


def _dumps(value: Any) -> bytes:
    return json.dumps(value, separators=(",", ":")).encode()
