"""server.client's jobs against the real service and its embedded runner: a learn job
followed over SSE through a dropped connection, wait, cancel, generalize, async events."""

from __future__ import annotations

import asyncio
from collections.abc import Iterator

import httpx
import pytest

from db.models import Role
from server.client import (
    AsyncCmpdbClient,
    CmpdbClient,
    Conflict,
    Invalid,
    IterationEvent,
    StaleVersion,
    StatusEvent,
)
from tests.client.conftest import Service
from tests.utils import cmp_create_body


class _FirstEventThenDrop(httpx.SyncByteStream):
    """A stream that breaks after its first event and half of the next line."""

    def __init__(self, inner: httpx.SyncByteStream) -> None:
        self._inner = inner

    def __iter__(self) -> Iterator[bytes]:
        buffer = b""
        for chunk in self._inner:
            buffer += chunk
            end = buffer.find(b"\n\n") + 2
            if 2 <= end < len(buffer):
                break
        yield buffer[: end + (len(buffer) - end) // 2]
        raise httpx.ReadError("connection dropped (test)")

    def close(self) -> None:
        self._inner.close()


class DroppingTransport(httpx.BaseTransport):
    """Real HTTP; the first event stream of each job is cut as by a dropped connection."""

    def __init__(self) -> None:
        self._http = httpx.HTTPTransport()
        self.last_event_ids: list[str | None] = []

    def handle_request(self, request: httpx.Request) -> httpx.Response:
        response = self._http.handle_request(request)
        if not request.url.path.endswith("/events"):
            return response
        self.last_event_ids.append(request.headers.get("last-event-id"))
        if len(self.last_event_ids) > 1:
            return response
        assert isinstance(response.stream, httpx.SyncByteStream)
        stream = _FirstEventThenDrop(response.stream)
        return httpx.Response(response.status_code, headers=response.headers, stream=stream)

    def close(self) -> None:
        self._http.close()


def _cursor(event_id: str) -> tuple[int, int]:
    iterations, statuses = event_id.split(".")
    return int(iterations), int(statuses)


@pytest.fixture(scope="module")
def learned(service: Service) -> int:
    """The id of a CMP learned by a real job."""
    with service.client() as client:
        cmp_id = client.create_cmp(cmp_create_body(name="learned")).id
        job = client.wait(client.create_job({"type": "learn", "cmp_id": cmp_id}).id, timeout_s=60)
    assert job.status == "succeeded", job.failure_reason
    return cmp_id


@pytest.mark.slow  # a job learned: not in make test-fast
def test_events_resume_after_a_dropped_connection_and_wait(service: Service) -> None:
    transport = DroppingTransport()
    with service.client(transport=transport) as client:
        cmp_id = client.create_cmp(cmp_create_body(name="followed", query=(0.0, 0.1))).id
        # e_c = 1 nm is out of reach: ten executions, then the job fails by its limit
        body = {"type": "learn", "cmp_id": cmp_id, "e_c": 1e-9, "max_iterations": 10}
        accepted = client.create_job(body)
        assert accepted.status == "queued"
        events = list(client.iter_events(accepted.id))  # while the job runs
        job = client.wait(accepted.id, timeout_s=30)
    assert job.status == "failed" and job.iterations_done == 10, job.failure_reason
    # The second connection resumed after the one event the first delivered whole.
    assert transport.last_event_ids == [None, events[0].id]
    statuses = [e.status for e in events if isinstance(e, StatusEvent)]
    iterations = [e.iteration for e in events if isinstance(e, IterationEvent)]
    assert statuses == ["queued", "running", "failed"]
    assert iterations == list(range(job.iterations_done))
    cursors = [_cursor(e.id) for e in events]
    assert cursors == sorted(set(cursors))  # none twice
    assert cursors[-1] == (len(iterations), len(statuses))  # none lost
    assert [e.e_p for e in events if isinstance(e, IterationEvent)] == job.e_p
    with service.client(Role.READER) as reader:
        assert list(reader.iter_events(accepted.id)) == events  # the finished job's replay
        rest = list(reader.iter_events(accepted.id, last_event_id=events[-2].id))
        assert rest == events[-1:]
        # after the last event the service sends nothing: the client asks the job, it's over
        assert list(reader.iter_events(accepted.id, last_event_id=events[-1].id)) == []
        page = reader.list_iterations(accepted.id, limit=2)
        assert page.count == job.iterations_done and len(page.data) == 2
        assert [row.trajectory for row in page.data] == [None, None]  # not asked for
        full = reader.list_iterations(accepted.id, limit=2, include_trajectory=True)
        assert all(row.trajectory and row.trajectory["positions_m"] for row in full.data)
        assert [row.e_p for row in full.data] == [row.e_p for row in page.data]
        assert reader.get_job(accepted.id) == job
        assert accepted.id in {j.id for j in reader.list_jobs(status="failed").data}


def test_cancel_and_the_conflicts_of_finished_jobs(service: Service, learned: int) -> None:
    with service.client() as client:
        slow = {"type": "learn", "cmp_id": learned, "init": "current", "e_c": 1e-9}
        slow["engine"] = "reference"  # seconds per job: it is still running when cancelled
        job_id = client.create_job({**slow, "max_iterations": 40}).id
        assert client.cancel_job(job_id).status in ("cancelled", "queued", "running")
        job = client.wait(job_id, timeout_s=30, poll_s=0.1)
        assert job.status == "cancelled"
        with pytest.raises(Conflict) as again:
            client.cancel_job(job_id)
        assert not isinstance(again.value, StaleVersion) and again.value.status == 409
        with pytest.raises(Conflict):
            client.resume_job(job_id)  # only an interrupted job resumes
        with pytest.raises(Invalid) as bad:
            client.create_job({"type": "learn", "cmp_id": learned, "max_iterations": 0})
        assert bad.value.fields == ["max_iterations"]


def test_generalize(service: Service, learned: int) -> None:
    with service.client(Role.READER) as reader:
        estimate = reader.generalize({"robot": "coman_arm", "query": [0.1, 0.0]})
        n_learned = reader.list_cmps(robot="coman_arm", status="learned").count
    assert n_learned >= 1  # this module's jobs learned them
    assert estimate.query_space == "goal_offset" and estimate.id is None  # not persisted
    assert estimate.n_examples == n_learned
    assert len(estimate.tp.w) == 4  # one row per joint of coman_arm
    with service.client(Role.WRITER) as writer:
        stored = writer.generalize({"robot": "coman_arm", "query": [0.1, 0.0], "persist": True})
        assert stored.id is not None
        assert writer.get_cmp(stored.id).provenance == "generalized"
        with pytest.raises(Invalid) as wrong:
            writer.generalize({"robot": "coman_arm", "query": [0.1, 0.0, 0.0]})
    assert wrong.value.fields == ["query"]


def test_async_events_and_wait(service: Service, learned: int) -> None:
    async def scenario() -> None:
        key = service.keys[Role.WRITER]
        async with AsyncCmpdbClient(service.base_url, api_key=key) as aio:
            accepted = await aio.create_job({"type": "evaluate", "cmp_id": learned})
            events = [event async for event in aio.iter_events(accepted.id)]
            job = await aio.wait(accepted.id, timeout_s=30)
            page = await aio.list_iterations(accepted.id)
            full = await aio.list_iterations(accepted.id, include_trajectory=True)
        assert job.status == "succeeded" and page.count == job.iterations_done == 1
        assert page.data[0].trajectory is None and full.data[0].trajectory is not None
        assert [getattr(e, "status", "iteration") for e in events] == [
            "queued",
            "running",
            "iteration",
            "succeeded",
        ]

    asyncio.run(scenario())


def test_wait_times_out(service: Service, learned: int) -> None:
    with service.client() as client:
        # The numpy reference engine, 40 executions: seconds, where the compiled exact loop
        # could end 15 executions before the 0.2 s wait did.
        slow = {"e_c": 1e-9, "max_iterations": 40, "engine": "reference"}
        job_id = client.create_job({"type": "learn", "cmp_id": learned, **slow}).id
        try:
            with pytest.raises(TimeoutError, match=f"job {job_id} is still"):
                client.wait(job_id, timeout_s=0.2, poll_s=0.05)
        finally:
            client.cancel_job(job_id)
            assert client.wait(job_id, timeout_s=30).status == "cancelled"


def _sse(*events: tuple[str, str, str]) -> bytes:
    return "".join(f"id: {i}\nevent: {kind}\ndata: {data}\n\n" for i, kind, data in events).encode()


def test_events_reconnect_when_the_stream_ends_before_the_job() -> None:
    seen: list[str | None] = []

    def proxy(request: httpx.Request) -> httpx.Response:
        seen.append(request.headers.get("last-event-id"))
        if len(seen) == 1:  # e.g. a proxy that closes long streams: ends, cleanly, mid-job
            body = b": a comment\n" + _sse(("0.1", "status", '{"status": "queued"}'))
        else:
            body = _sse(("0.2", "status", '{"status": "running"}')) + b"event: status\n"
            body += b'id: 0.3\ndata: {"status":\ndata: "cancelled"}\n\n'  # data on two lines
        return httpx.Response(200, content=body, headers={"content-type": "text/event-stream"})

    with CmpdbClient("http://cmpdb.test", transport=httpx.MockTransport(proxy)) as client:
        events = list(client.iter_events(7))
    assert seen == [None, "0.1"]
    assert [(e.id, getattr(e, "status", None)) for e in events] == [
        ("0.1", "queued"),
        ("0.2", "running"),
        ("0.3", "cancelled"),
    ]
