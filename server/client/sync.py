"""``CmpdbClient``: the blocking client, one method per operation of the REST API."""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, TypeVar

import httpx

from server.api.schemas.access import AuditEventsPublic, KeyCreate, KeyCreated, KeysPublic
from server.api.schemas.cmps import (
    CmpCreate,
    CmpPublic,
    CmpsPublic,
    CmpStatusName,
    CmpUpdate,
    TrajectoryPublic,
)
from server.api.schemas.generalize import GeneralizationPublic, GeneralizeRequest
from server.api.schemas.hardware import (
    HardwareClaimed,
    HardwareExecution,
    HardwareLog,
    HardwareLogResult,
)
from server.api.schemas.health import HealthPublic, ReadyPublic
from server.api.schemas.jobs import (
    JobAccepted,
    JobIterationsPublic,
    JobPublic,
    JobsPublic,
    JobStatusName,
)
from server.api.schemas.robots import RobotCreate, RobotPublic, RobotsPublic
from server.api.schemas.transfer import CmpExport
from server.client import calls
from server.client.base import DEFAULT_BASE_URL, DEFAULT_WAIT_S, ClientConfig, reply
from server.client.base import transport_error as _lost
from server.client.events import FINAL_STATUSES, EventFollower, JobEvent
from server.client.recordings import cmp_body, read_recordings

T = TypeVar("T")


class CmpdbClient:
    """A client of one cmpdb service; errors are ``server.client.errors`` exceptions.

    ``http``: an httpx.Client to send with (yours to close), or ``transport`` for the one
    made here (tests: ``httpx.MockTransport``). Use it as a context manager, or ``close()``.
    """

    def __init__(
        self,
        base_url: str = DEFAULT_BASE_URL,
        *,
        api_key: str | None = None,
        timeout_s: float = 30.0,
        http: httpx.Client | None = None,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        self.config = ClientConfig(base_url, api_key, timeout_s)
        self._owned = http is None
        self._http = http if http is not None else httpx.Client(transport=transport)

    def close(self) -> None:
        if self._owned:
            self._http.close()

    def __enter__(self) -> CmpdbClient:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

    def _send(self, call: calls.Call[T]) -> T:
        try:
            response = self._http.request(
                call.method,
                self.config.url(call),
                params=call.params(),
                json=call.json(),
                headers=self.config.headers(),
                timeout=self.config.timeout_s,
            )
        except httpx.TransportError as exc:
            raise _lost(call, exc) from exc
        return reply(call, response)

    # --- health and robots ------------------------------------------------------------------

    def health(self) -> HealthPublic:
        """Liveness; ``status`` "degraded" (a 503) when the database does not answer."""
        return self._send(calls.health())

    def ready(self) -> ReadyPublic:
        """Readiness checks; ``status`` "not ready" (a 503) when any fails."""
        return self._send(calls.ready())

    def list_robots(self) -> RobotsPublic:
        return self._send(calls.list_robots())

    def get_robot(self, robot: str) -> RobotPublic:
        return self._send(calls.get_robot(robot))

    def register_robot(self, body: RobotCreate | Mapping[str, Any]) -> RobotPublic:
        """Register a robot (admin): a zip of its MJCF and meshes, or a Menagerie model."""
        return self._send(calls.register_robot(body))

    def delete_robot(self, robot: str) -> None:
        """Delete a registered robot (admin); a 409 while CMPs or jobs use it."""
        return self._send(calls.delete_robot(robot))

    # --- CMPs ---------------------------------------------------------------------------------

    def create_cmp(self, body: CmpCreate | Mapping[str, Any]) -> CmpPublic:
        """Fit the DMP to a demonstration; an untrained CMP (no TP yet)."""
        return self._send(calls.create_cmp(body))

    def create_cmp_from_files(
        self,
        robot: str,
        name: str,
        query: Sequence[float],
        files: Iterable[str | Path],
        *,
        query_space: str | None = None,
        units: str = "m",
        smoothing: str | float | None = None,
        n_basis: int | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> CmpPublic:
        """``create_cmp`` from recorded demonstrations, one DMP fitted to them all: CSV
        (header t,x,y,z), NPY, NPZ or JSON files (``server.client.recordings``), positions
        in ``units`` ("m" or "mm"). Every file is read and checked first: a bad one raises
        RecordingError (the file, the line, what is wrong) and nothing is sent. An option
        left None takes the service's default (smoothing "auto", n_basis 30)."""
        demonstrations = read_recordings(files, units=units)
        body = cmp_body(
            robot,
            name,
            query,
            demonstrations,
            query_space=query_space,
            smoothing=smoothing,
            n_basis=n_basis,
            metadata=None if metadata is None else dict(metadata),
        )
        return self.create_cmp(body)

    def list_cmps(
        self,
        *,
        robot: str | None = None,
        status: CmpStatusName | None = None,
        query_space: str | None = None,
        limit: int | None = None,
        offset: int | None = None,
    ) -> CmpsPublic:
        """One page ordered by id; ``count`` covers all pages. None: the service's default."""
        return self._send(
            calls.list_cmps(
                robot=robot, status=status, query_space=query_space, limit=limit, offset=offset
            )
        )

    def get_cmp(self, cmp_id: int) -> CmpPublic:
        return self._send(calls.get_cmp(cmp_id))

    def update_cmp(self, cmp_id: int, body: CmpUpdate | Mapping[str, Any]) -> CmpPublic:
        """Rename or replace the metadata; ``StaleVersion`` when ``version`` is not current."""
        return self._send(calls.update_cmp(cmp_id, body))

    def delete_cmp(self, cmp_id: int, *, version: int | None = None) -> None:
        """Delete (admin); with ``version``, only at that version (else ``StaleVersion``)."""
        return self._send(calls.delete_cmp(cmp_id, version))

    def get_trajectory(self, cmp_id: int, *, dt: float | None = None) -> TrajectoryPublic:
        """The DMP's desired motion sampled every ``dt`` [s] (service default 0.01)."""
        return self._send(calls.get_trajectory(cmp_id, dt))

    def export_cmp(self, cmp_id: int) -> CmpExport:
        return self._send(calls.export_cmp(cmp_id))

    def import_cmp(self, body: CmpExport | Mapping[str, Any]) -> CmpPublic:
        """Store an export as a new CMP (new id, version 1, provenance ``imported``)."""
        return self._send(calls.import_cmp(body))

    def generalize(self, body: GeneralizeRequest | Mapping[str, Any]) -> GeneralizationPublic:
        """GPR estimate of DMP and TP at ``query`` (eq. 15-16); ``persist`` stores it."""
        return self._send(calls.generalize(body))

    # --- jobs ---------------------------------------------------------------------------------

    def create_job(self, body: calls.JobBody) -> JobAccepted:
        """Queue a learn, expand or evaluate job."""
        return self._send(calls.create_job(body))

    def list_jobs(
        self,
        *,
        status: JobStatusName | None = None,
        limit: int | None = None,
        offset: int | None = None,
    ) -> JobsPublic:
        return self._send(calls.list_jobs(status=status, limit=limit, offset=offset))

    def get_job(self, job_id: int) -> JobPublic:
        return self._send(calls.get_job(job_id))

    def list_iterations(
        self,
        job_id: int,
        *,
        limit: int | None = None,
        offset: int | None = None,
        include_trajectory: bool = False,
    ) -> JobIterationsPublic:
        """One page of executions; their ``trajectory`` (large) only with
        ``include_trajectory``, else None."""
        call = calls.list_iterations(
            job_id, limit=limit, offset=offset, include_trajectory=include_trajectory
        )
        return self._send(call)

    def cancel_job(self, job_id: int) -> JobAccepted:
        """Queued jobs stop at once, running ones within one iteration; ``Conflict`` if over."""
        return self._send(calls.cancel_job(job_id))

    def claim_job(self, job_id: int, client: str = "robot") -> HardwareClaimed:
        """A robot client takes a waiting hardware job; keep the reply's ``claim``."""
        return self._send(calls.claim_job(job_id, {"client": client}))

    def next_execution(self, job_id: int, claim: str) -> HardwareExecution:
        """What the robot runs next in the hardware job it holds (``done``: nothing)."""
        return self._send(calls.next_execution(job_id, {"claim": claim}))

    def post_execution(
        self, job_id: int, body: HardwareLog | Mapping[str, Any]
    ) -> HardwareLogResult:
        """One execution's log; a retry of the same ``sequence`` stores nothing twice."""
        return self._send(calls.post_execution(job_id, body))

    def resume_job(self, job_id: int) -> JobAccepted:
        """Continue an interrupted job from its last persisted TP."""
        return self._send(calls.resume_job(job_id))

    def iter_events(
        self,
        job_id: int,
        *,
        last_event_id: str | None = None,
        retries: int = 5,
        read_timeout_s: float | None = 60.0,
    ) -> Iterator[JobEvent]:
        """The job's status and iteration events from the start (or after
        ``last_event_id``) until the service ends the stream: the job is over.

        A dropped connection is resumed with ``Last-Event-ID`` (no event lost or repeated);
        ``ConnectionFailed`` after ``retries`` failed reconnections in a row. A stream quiet
        for ``read_timeout_s`` [s] (None: no limit), or one ended before the job's final
        status (a proxy), is resumed too.
        """
        call = calls.iter_events(job_id)
        follow = EventFollower(last_event_id, retries=retries, backoff_s=0.5)
        timeout = self.config.stream_timeout(read_timeout_s)
        while True:
            try:
                headers = self.config.headers({"Accept": "text/event-stream", **follow.headers()})
                with self._http.stream(
                    "GET", self.config.url(call), headers=headers, timeout=timeout
                ) as response:
                    if not response.is_success:
                        response.read()
                        reply(call, response)  # raises its error
                    follow.connected()
                    for line in response.iter_lines():
                        event = follow.feed(line)
                        if event is not None:
                            yield event
                if follow.over:
                    return
                if not follow.progressed:
                    job = self.get_job(job_id)
                    if job.status in FINAL_STATUSES:
                        return
                time.sleep(follow.ended_early())
            except httpx.TransportError as exc:
                time.sleep(follow.failed(exc))

    def wait(
        self, job_id: int, *, timeout_s: float = DEFAULT_WAIT_S, poll_s: float = 0.5
    ) -> JobPublic:
        """The job once it is over (a status of ``FINAL_STATUSES``, e.g. succeeded); raises
        TimeoutError when it is still going after ``timeout_s`` [s]."""
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.get_job(job_id)
            if job.status in FINAL_STATUSES:
                return job
            if time.monotonic() >= deadline:
                raise TimeoutError(f"job {job_id} is still {job.status} after {timeout_s} s")
            time.sleep(min(poll_s, max(0.0, deadline - time.monotonic())))

    # --- API keys and audit (admin) ---------------------------------------------------------

    def list_keys(self) -> KeysPublic:
        return self._send(calls.list_keys())

    def create_key(self, body: KeyCreate | Mapping[str, Any]) -> KeyCreated:
        """A new key (``.key``, shown this once) for ``name`` with ``role``."""
        return self._send(calls.create_key(body))

    def revoke_key(self, key_id: int) -> None:
        return self._send(calls.revoke_key(key_id))

    def list_audit(
        self, *, limit: int | None = None, before_id: int | None = None
    ) -> AuditEventsPublic:
        """Key management and deletes, newest first; ``before_id`` pages back."""
        return self._send(calls.list_audit(limit=limit, before_id=before_id))
