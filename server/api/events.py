"""The SSE stream of one job, polled from the database (works for every runner).

Served by FastAPI's ``EventSourceResponse`` (the route yields ``ServerSentEvent``s), which
also sends the keep-alive: a ``: ping`` comment after 15 s without an event, so that
proxies (which cut idle streams at about 60 s) keep a queued job's stream open.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator, Awaitable, Callable
from typing import Any

from fastapi import Request
from fastapi.sse import ServerSentEvent
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from db.models import JobStatus
from db.repository import jobs as repo
from db.vocabulary import FINISHED_JOB_STATUSES
from server.api.schemas.jobs import JobIterationMetrics

POLL_S = 0.2
#: OpenAPI of a 200 from GET /jobs/{id}/events: one item per ``_event`` below.
EVENTS_RESPONSE: dict[str, Any] = {
    "description": "Server-Sent Events: `status` and `iteration`, each with JSON data",
    "content": {
        "text/event-stream": {
            "itemSchema": {
                "type": "object",
                "required": ["id", "event", "data"],
                "properties": {
                    "id": {"type": "string", "pattern": r"^[0-9]+\.[0-9]+$"},
                    "event": {"enum": ["status", "iteration"]},
                    "data": {
                        "type": "string",
                        "contentMediaType": "application/json",
                        "contentSchema": {"type": "object"},
                    },
                },
            }
        }
    },
}


def _cursor(last_event_id: str | None) -> tuple[int, int]:
    try:
        sent_iterations, sent_statuses = (int(part) for part in (last_event_id or "").split("."))
        return max(0, sent_iterations), max(0, sent_statuses)
    except ValueError:
        return 0, 0


def _snapshot(database: Database, job_id: int, after: int) -> tuple[list[str], list[Any]]:
    with database.read() as session:
        history = list(repo.get_job(session, job_id=job_id).status_history)
        # The metrics only: each poll would otherwise decode every row's trajectory JSON.
        rows = repo.list_iterations(
            session, job_id=job_id, after=after, limit=500, with_trajectory=False
        )
        return history, [JobIterationMetrics.model_validate(r).model_dump() for r in rows]


def _event(kind: str, cursor: tuple[int, int], data: dict[str, Any]) -> ServerSentEvent:
    # raw_data: the JSON exactly as json.dumps wrote it before (FastAPI's own encoding of
    # ``data`` would turn non-finite floats into null).
    return ServerSentEvent(id=f"{cursor[0]}.{cursor[1]}", event=kind, raw_data=json.dumps(data))


async def job_events(
    database: Database,
    job_id: int,
    *,
    last_event_id: str | None,
    request: Request,
    still_allowed: Callable[[], Awaitable[bool]] | None = None,
) -> AsyncIterator[ServerSentEvent]:
    """The job's events until it finishes or the client leaves; ``still_allowed`` is asked
    before each poll, and the stream ends when it says no (its key was revoked)."""
    sent_iterations, sent_statuses = _cursor(last_event_id)
    while True:
        history, rows = await run_in_threadpool(_snapshot, database, job_id, sent_iterations - 1)
        # Statuses that precede the new iterations (queued, running) go first, the final
        # one after them, so a client sees the lifecycle in order.
        pending = history[sent_statuses:]
        final = pending[-1] if pending and JobStatus(pending[-1]) in FINISHED_JOB_STATUSES else None
        for status in pending[: len(pending) - (1 if final else 0)]:
            sent_statuses += 1
            yield _event("status", (sent_iterations, sent_statuses), {"status": status})
        for row in rows:
            sent_iterations = row["iteration"] + 1
            yield _event("iteration", (sent_iterations, sent_statuses), row)
        if final is not None:
            sent_statuses += 1
            yield _event("status", (sent_iterations, sent_statuses), {"status": final})
            return
        if history and JobStatus(history[-1]) in FINISHED_JOB_STATUSES and not pending:
            return
        if await request.is_disconnected():
            return
        if still_allowed is not None and not await still_allowed():
            return
        await asyncio.sleep(POLL_S)
