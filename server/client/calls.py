"""Every operation of the service as a ``Call``: method, path, query, body and reply type.

The sync and async clients send these; only the I/O differs between them. ``OPERATIONS``
maps each client method to its (METHOD, path) in the service's OpenAPI, and the tests check
that it covers every operation there: a new route cannot go without a client method.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Generic, TypeVar
from urllib.parse import quote

from pydantic import BaseModel

from server.api.schemas.access import AuditEventsPublic, KeyCreate, KeyCreated, KeysPublic
from server.api.schemas.cmps import CmpCreate, CmpPublic, CmpsPublic, CmpUpdate, TrajectoryPublic
from server.api.schemas.generalize import GeneralizationPublic, GeneralizeRequest
from server.api.schemas.hardware import (
    HardwareClaim,
    HardwareClaimed,
    HardwareClaimHeld,
    HardwareExecution,
    HardwareLog,
    HardwareLogResult,
)
from server.api.schemas.health import HealthPublic, ReadyPublic
from server.api.schemas.jobs import (
    EvaluateJobCreate,
    ExpandJobCreate,
    JobAccepted,
    JobIterationsPublic,
    JobPublic,
    JobsPublic,
    LearnJobCreate,
)
from server.api.schemas.robots import RobotCreate, RobotPublic, RobotsPublic
from server.api.schemas.transfer import CmpExport

API = "/api/v1"
#: Client method -> (METHOD, path) of the OpenAPI operation it calls.
OPERATIONS: dict[str, tuple[str, str]] = {
    "health": ("GET", f"{API}/health"),
    "ready": ("GET", f"{API}/ready"),
    "list_robots": ("GET", f"{API}/robots"),
    "get_robot": ("GET", f"{API}/robots/{{robot}}"),
    "register_robot": ("POST", f"{API}/robots"),
    "delete_robot": ("DELETE", f"{API}/robots/{{robot}}"),
    "create_cmp": ("POST", f"{API}/cmps"),
    "list_cmps": ("GET", f"{API}/cmps"),
    "get_cmp": ("GET", f"{API}/cmps/{{cmp_id}}"),
    "update_cmp": ("PATCH", f"{API}/cmps/{{cmp_id}}"),
    "delete_cmp": ("DELETE", f"{API}/cmps/{{cmp_id}}"),
    "get_trajectory": ("GET", f"{API}/cmps/{{cmp_id}}/trajectory"),
    "export_cmp": ("GET", f"{API}/cmps/{{cmp_id}}/export"),
    "import_cmp": ("POST", f"{API}/cmps/import"),
    "generalize": ("POST", f"{API}/generalize"),
    "create_job": ("POST", f"{API}/jobs"),
    "list_jobs": ("GET", f"{API}/jobs"),
    "get_job": ("GET", f"{API}/jobs/{{job_id}}"),
    "list_iterations": ("GET", f"{API}/jobs/{{job_id}}/iterations"),
    "cancel_job": ("POST", f"{API}/jobs/{{job_id}}/cancel"),
    "resume_job": ("POST", f"{API}/jobs/{{job_id}}/resume"),
    "iter_events": ("GET", f"{API}/jobs/{{job_id}}/events"),
    "claim_job": ("POST", f"{API}/jobs/{{job_id}}/claim"),
    "next_execution": ("POST", f"{API}/jobs/{{job_id}}/executions/next"),
    "post_execution": ("POST", f"{API}/jobs/{{job_id}}/executions"),
    "list_keys": ("GET", f"{API}/keys"),
    "create_key": ("POST", f"{API}/keys"),
    "revoke_key": ("DELETE", f"{API}/keys/{{key_id}}"),
    "list_audit": ("GET", f"{API}/audit"),
}
#: Operations that send a version: their only 409 is a stale version.
VERSIONED = frozenset({"update_cmp", "delete_cmp"})

T = TypeVar("T")
#: A request body: the service's schema, or a plain mapping sent as it is (the service
#: validates it either way, and a bad field comes back as an ``Invalid`` naming it).
Body = BaseModel | Mapping[str, Any]
JobBody = LearnJobCreate | ExpandJobCreate | EvaluateJobCreate | Mapping[str, Any]


def _no_content(_: bytes) -> None:
    return None


@dataclass(frozen=True)
class Call(Generic[T]):
    """One request to make and how to read its successful reply."""

    operation: str
    parse: Callable[[bytes], T]
    path_params: Mapping[str, object] = field(default_factory=dict)
    query: Mapping[str, object | None] = field(default_factory=dict)
    body: Body | None = None
    #: Error statuses whose body is still the reply (health and ready answer 503 so).
    also_ok: frozenset[int] = frozenset()

    @property
    def method(self) -> str:
        return OPERATIONS[self.operation][0]

    @property
    def path(self) -> str:
        values = {k: quote(str(v), safe="") for k, v in self.path_params.items()}
        return OPERATIONS[self.operation][1].format(**values)

    @property
    def versioned(self) -> bool:
        return self.operation in VERSIONED

    def params(self) -> dict[str, str]:
        """The query string; None means "the service's default" and is left out."""
        return {k: _query_value(v) for k, v in self.query.items() if v is not None}

    def json(self) -> Any:
        if self.body is None:
            return None
        if isinstance(self.body, BaseModel):
            return self.body.model_dump(mode="json", by_alias=True, exclude_unset=True)
        return dict(self.body)


def _query_value(value: object) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def health() -> Call[HealthPublic]:
    return Call("health", HealthPublic.model_validate_json, also_ok=frozenset({503}))


def ready() -> Call[ReadyPublic]:
    return Call("ready", ReadyPublic.model_validate_json, also_ok=frozenset({503}))


def list_robots() -> Call[RobotsPublic]:
    return Call("list_robots", RobotsPublic.model_validate_json)


def get_robot(robot: str) -> Call[RobotPublic]:
    return Call("get_robot", RobotPublic.model_validate_json, {"robot": robot})


def register_robot(body: RobotCreate | Mapping[str, Any]) -> Call[RobotPublic]:
    return Call("register_robot", RobotPublic.model_validate_json, body=body)


def delete_robot(robot: str) -> Call[None]:
    return Call("delete_robot", _no_content, {"robot": robot})


def create_cmp(body: CmpCreate | Mapping[str, Any]) -> Call[CmpPublic]:
    return Call("create_cmp", CmpPublic.model_validate_json, body=body)


def list_cmps(**query: object | None) -> Call[CmpsPublic]:
    return Call("list_cmps", CmpsPublic.model_validate_json, query=query)


def get_cmp(cmp_id: int) -> Call[CmpPublic]:
    return Call("get_cmp", CmpPublic.model_validate_json, {"cmp_id": cmp_id})


def update_cmp(cmp_id: int, body: CmpUpdate | Mapping[str, Any]) -> Call[CmpPublic]:
    return Call("update_cmp", CmpPublic.model_validate_json, {"cmp_id": cmp_id}, body=body)


def delete_cmp(cmp_id: int, version: int | None) -> Call[None]:
    return Call("delete_cmp", _no_content, {"cmp_id": cmp_id}, {"version": version})


def get_trajectory(cmp_id: int, dt: float | None) -> Call[TrajectoryPublic]:
    parse = TrajectoryPublic.model_validate_json
    return Call("get_trajectory", parse, {"cmp_id": cmp_id}, {"dt": dt})


def export_cmp(cmp_id: int) -> Call[CmpExport]:
    return Call("export_cmp", CmpExport.model_validate_json, {"cmp_id": cmp_id})


def import_cmp(body: CmpExport | Mapping[str, Any]) -> Call[CmpPublic]:
    return Call("import_cmp", CmpPublic.model_validate_json, body=body)


def generalize(body: GeneralizeRequest | Mapping[str, Any]) -> Call[GeneralizationPublic]:
    return Call("generalize", GeneralizationPublic.model_validate_json, body=body)


def create_job(body: JobBody) -> Call[JobAccepted]:
    return Call("create_job", JobAccepted.model_validate_json, body=body)


def list_jobs(**query: object | None) -> Call[JobsPublic]:
    return Call("list_jobs", JobsPublic.model_validate_json, query=query)


def get_job(job_id: int) -> Call[JobPublic]:
    return Call("get_job", JobPublic.model_validate_json, {"job_id": job_id})


def list_iterations(
    job_id: int, *, include_trajectory: bool = False, **query: object | None
) -> Call[JobIterationsPublic]:
    parse = JobIterationsPublic.model_validate_json
    include = "trajectory" if include_trajectory else None
    return Call("list_iterations", parse, {"job_id": job_id}, {**query, "include": include})


def cancel_job(job_id: int) -> Call[JobAccepted]:
    return Call("cancel_job", JobAccepted.model_validate_json, {"job_id": job_id})


def resume_job(job_id: int) -> Call[JobAccepted]:
    return Call("resume_job", JobAccepted.model_validate_json, {"job_id": job_id})


def iter_events(job_id: int) -> Call[None]:
    """The stream's request; the clients read its body as events (``events.EventFollower``)."""
    return Call("iter_events", _no_content, {"job_id": job_id})


def claim_job(job_id: int, body: HardwareClaim | Mapping[str, Any]) -> Call[HardwareClaimed]:
    return Call("claim_job", HardwareClaimed.model_validate_json, {"job_id": job_id}, body=body)


def next_execution(
    job_id: int, body: HardwareClaimHeld | Mapping[str, Any]
) -> Call[HardwareExecution]:
    parse = HardwareExecution.model_validate_json
    return Call("next_execution", parse, {"job_id": job_id}, body=body)


def post_execution(job_id: int, body: HardwareLog | Mapping[str, Any]) -> Call[HardwareLogResult]:
    parse = HardwareLogResult.model_validate_json
    return Call("post_execution", parse, {"job_id": job_id}, body=body)


def list_keys() -> Call[KeysPublic]:
    return Call("list_keys", KeysPublic.model_validate_json)


def create_key(body: KeyCreate | Mapping[str, Any]) -> Call[KeyCreated]:
    return Call("create_key", KeyCreated.model_validate_json, body=body)


def revoke_key(key_id: int) -> Call[None]:
    return Call("revoke_key", _no_content, {"key_id": key_id})


def list_audit(**query: object | None) -> Call[AuditEventsPublic]:
    return Call("list_audit", AuditEventsPublic.model_validate_json, query=query)
