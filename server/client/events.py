"""The Server-Sent Events of GET /api/v1/jobs/{id}/events, typed and resumable.

The service names each event ``<iterations sent>.<statuses sent>`` (server.api.events), so
a reconnection that sends the last id it saw as ``Last-Event-ID`` gets exactly the events
after it: none lost, none twice. ``EventFollower`` keeps that id across connections; the
sync and async clients only do the I/O around it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, cast

import httpx

from server.api.schemas.jobs import FINISHED_JOB_STATUSES, JobStatusName
from server.client.errors import ConnectionFailed

#: After these the job cannot change without a new request: the service ends the stream.
FINAL_STATUSES = frozenset(status.value for status in FINISHED_JOB_STATUSES)


@dataclass(frozen=True)
class StatusEvent:
    """The job entered ``status`` (queued, running, then one of FINAL_STATUSES)."""

    id: str
    status: JobStatusName

    @property
    def final(self) -> bool:
        return self.status in FINAL_STATUSES


@dataclass(frozen=True)
class IterationEvent:
    """One execution finished (``iteration`` counts all of the job's executions).

    The metrics are those of ``db.iteration.IterationMetrics`` (tests/db/test_iteration.py).
    """

    id: str
    iteration: int
    query_index: int
    query_iteration: int
    e_p: float  # summed tracking error, eq. 14 [m]
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: float
    peak_contact_force_n: float = 0.0  # [N]; 0 without contact (older servers omit it)


JobEvent = StatusEvent | IterationEvent
_ITERATION_FIELDS = tuple(f for f in IterationEvent.__dataclass_fields__ if f != "id")


def job_event(kind: str, event_id: str, data: dict[str, Any]) -> JobEvent | None:
    """The typed event, or None for a kind this client does not know (skipped)."""
    if kind == "status":
        return StatusEvent(id=event_id, status=cast(JobStatusName, data["status"]))
    if kind == "iteration":
        fields = {name: data[name] for name in _ITERATION_FIELDS if name in data}
        return IterationEvent(event_id, **fields)
    return None


class SseDecoder:
    """Lines of one text/event-stream in, events out (the WHATWG HTML parsing rules:
    ``field: value`` lines, ``:`` comments, a blank line dispatches)."""

    def __init__(self) -> None:
        self._kind = ""
        self._data: list[str] = []
        self._id: str | None = None

    def feed(self, line: str) -> tuple[str, str | None, str] | None:
        """(event type, id, data) when ``line`` ends an event, else None."""
        if not line:
            if not self._data:
                self._kind = ""
                return None
            event = (self._kind or "message", self._id, "\n".join(self._data))
            self._kind, self._data = "", []
            return event
        if line.startswith(":"):
            return None
        name, _, value = line.partition(":")
        value = value.removeprefix(" ")
        if name == "event":
            self._kind = value
        elif name == "data":
            self._data.append(value)
        elif name == "id" and "\0" not in value:
            self._id = value
        return None


class EventFollower:
    """One job's stream across connections: the ``Last-Event-ID`` to send, and when to
    give up. A read timeout (a quiet job) reconnects at once and freely; other transport
    errors count against ``retries``, reset by every event received: the first reconnects
    at once, the next after ``backoff_s``, doubling up to 5 s."""

    def __init__(self, last_event_id: str | None, *, retries: int, backoff_s: float) -> None:
        self.last_event_id = last_event_id
        self.retries = retries
        self.backoff_s = backoff_s
        self._failures = 0
        self._decoder = SseDecoder()
        self._received = 0
        self._final = False

    def headers(self) -> dict[str, str]:
        return {} if self.last_event_id is None else {"Last-Event-ID": self.last_event_id}

    def connected(self) -> None:
        """A new connection answered 200: a half-received event of the last one is dropped."""
        self._decoder = SseDecoder()
        self._received = 0

    def feed(self, line: str) -> JobEvent | None:
        raw = self._decoder.feed(line)
        if raw is None:
            return None
        kind, event_id, data = raw
        if event_id is not None:
            self.last_event_id = event_id
        self._failures = 0
        self._received += 1
        event = job_event(kind, event_id or "", json.loads(data))
        if isinstance(event, StatusEvent):
            self._final = event.final
        return event

    @property
    def over(self) -> bool:
        """The job's final status came: the stream is complete."""
        return self._final

    @property
    def progressed(self) -> bool:
        """The current connection brought at least one event."""
        return self._received > 0

    def ended_early(self) -> float:
        """The stream ended cleanly before the final status (a proxy may cut long streams,
        and a job that is over sends nothing after its last event: ask it first, when not
        ``progressed``): seconds to wait before reconnecting; raises when out of retries."""
        if self.progressed:
            return 0.0
        return self._retry_in(ConnectionFailed("the event stream ends without events"))

    def failed(self, exc: httpx.TransportError) -> float:
        """Seconds to wait before reconnecting after ``exc``; raises when out of retries."""
        if isinstance(exc, httpx.ReadTimeout):
            return 0.0
        error = ConnectionFailed(f"event stream lost: {type(exc).__name__}: {exc}")
        error.__cause__ = exc
        return self._retry_in(error)

    def _retry_in(self, error: ConnectionFailed) -> float:
        self._failures += 1
        if self._failures > self.retries:
            raise error
        if self._failures == 1:
            return 0.0  # a dropped connection: the service is likely still there
        return min(self.backoff_s * 2 ** (self._failures - 2), 5.0)
