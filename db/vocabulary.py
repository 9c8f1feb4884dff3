"""The closed vocabularies: a CMP's status and provenance, a job's status, how a query of an
expand job ended, where a robot's model comes from, an API key's role.

The one place they are spelled. The tables' CHECK constraints (``db.models``), the
repository, the runners, the API's request and response types (so the OpenAPI enums and
the client's parameter types) and the viewer all take them from here. Each enum has a
``Literal`` twin for the type checker and pydantic; a ``Literal`` cannot be built from an
enum in a way a type checker reads, so the twin is written out beside it and this module
refuses to import when the two differ.

``server.learning.expansion`` spells three provenances as plain strings (the pure core
imports no ``db``); tests/db/test_vocabulary.py holds them to :class:`Provenance`.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Any, Literal, get_args


class CmpStatus(StrEnum):
    UNTRAINED = "untrained"
    LEARNED = "learned"


class Provenance(StrEnum):
    """Where a CMP's TP came from."""

    ZERO = "zero"
    GENERALIZED = "generalized"
    LEARNED_FROM_GENERALIZED = "learned_from_generalized"
    IMPORTED = "imported"
    #: Learned by a hardware job: on the robot's own executions (issue 24).
    LEARNED_ON_HARDWARE = "learned_on_hardware"


class JobStatus(StrEnum):
    QUEUED = "queued"
    #: A hardware job no robot client holds yet (POST /jobs/{id}/claim takes it).
    WAITING = "waiting"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    #: An expand job that stored a CMP for some queries and failed others (query_results).
    PARTIAL = "partial"
    FAILED = "failed"
    CANCELLED = "cancelled"
    INTERRUPTED = "interrupted"


class ExpandOutcome(StrEnum):
    """How one query of an expand job ended (``jobs.query_results[i]["outcome"]``)."""

    #: The GPR estimate met e_c at once: stored with 0 learning iterations.
    STORED_GENERALIZED = "stored_generalized"
    LEARNED = "learned"
    FAILED = "failed"


class RobotSource(StrEnum):
    """Where a robot's model comes from (``robots.source``): this version's code, or a user's
    registration of an MJCF file or a MuJoCo Menagerie model."""

    BUILT_IN = "built-in"
    MJCF = "mjcf"
    MENAGERIE = "menagerie"


class Role(StrEnum):
    """What an API key may do; each role includes the ones before it."""

    READER = "reader"  # every GET, the SSE streams, the viewer
    WRITER = "writer"  # create and patch CMPs, persisting generalize, launch/cancel jobs
    ADMIN = "admin"  # delete, manage keys, read the audit log


CmpStatusName = Literal["untrained", "learned"]
ProvenanceName = Literal[
    "zero", "generalized", "learned_from_generalized", "imported", "learned_on_hardware"
]
JobStatusName = Literal[
    "queued", "waiting", "running", "succeeded", "partial", "failed", "cancelled", "interrupted"
]
ExpandOutcomeName = Literal["stored_generalized", "learned", "failed"]
RobotSourceName = Literal["built-in", "mjcf", "menagerie"]
RoleName = Literal["reader", "writer", "admin"]

#: A job that may still add iterations; every other status is finished.
ACTIVE_JOB_STATUSES = frozenset({JobStatus.QUEUED, JobStatus.WAITING, JobStatus.RUNNING})
#: Finished: the job cannot change without a new request (an interrupted one may be
#: resumed); its SSE stream ends.
FINISHED_JOB_STATUSES = frozenset(JobStatus) - ACTIVE_JOB_STATUSES
#: Finished for good: no request changes it any more (it has a ``finished_at``).
TERMINAL_JOB_STATUSES = FINISHED_JOB_STATUSES - {JobStatus.INTERRUPTED}

#: Every status change a job may make, and nothing else (``db.repository.jobs`` refuses the
#: rest; the README lists them). A finished job (succeeded, partial, failed, cancelled)
#: never changes again, so a stale run can never turn ``failed`` into ``succeeded``.
JOB_TRANSITIONS: dict[JobStatus, frozenset[JobStatus]] = {
    # a runner claims it; cancel; a resume that no runner took goes back
    JobStatus.QUEUED: frozenset({JobStatus.RUNNING, JobStatus.CANCELLED, JobStatus.INTERRUPTED}),
    # a hardware job: a robot client claims it; cancel
    JobStatus.WAITING: frozenset({JobStatus.RUNNING, JobStatus.CANCELLED}),
    # its run ends; a dead worker, a restart or a database fault interrupts it; a silent
    # worker's job is taken over (queued again, with resume)
    JobStatus.RUNNING: frozenset(
        {
            JobStatus.SUCCEEDED,
            JobStatus.PARTIAL,
            JobStatus.FAILED,
            JobStatus.CANCELLED,
            JobStatus.INTERRUPTED,
            JobStatus.QUEUED,
        }
    ),
    # resume (a hardware job waits for a robot client again); cancel
    JobStatus.INTERRUPTED: frozenset({JobStatus.QUEUED, JobStatus.WAITING, JobStatus.CANCELLED}),
    **{status: frozenset() for status in TERMINAL_JOB_STATUSES},
}


def _spelled_alike(literal: Any, enum: type[StrEnum]) -> None:
    if get_args(literal) != tuple(member.value for member in enum):
        raise RuntimeError(f"{enum.__name__}: Literal {get_args(literal)} != the enum's values")


for _literal, _enum in (
    (CmpStatusName, CmpStatus),
    (ProvenanceName, Provenance),
    (JobStatusName, JobStatus),
    (ExpandOutcomeName, ExpandOutcome),
    (RobotSourceName, RobotSource),
    (RoleName, Role),
):
    _spelled_alike(_literal, _enum)
