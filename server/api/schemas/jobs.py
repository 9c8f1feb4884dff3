"""Job schemas by role: LearnJobCreate / ExpandJobCreate (POST), JobPublic / JobsPublic."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from server.api.schemas.common import MAX_ROW_ID, STRICT_INPUT, Matrix

JobStatusName = Literal["queued", "running", "succeeded", "failed", "cancelled", "interrupted"]
EngineName = Literal["batched", "online"]
EC = Annotated[
    float | None,
    Field(
        gt=0,
        description="e_c of eq. 14: threshold on e_p, the summed error [m]. "
        "Default: 1 mm mean error per step.",
    ),
]
MaxIterations = Annotated[int | None, Field(ge=1, le=100)]


class LearnJobCreate(BaseModel):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={"examples": [{"type": "learn", "cmp_id": 1, "init": "zero"}]},
    )

    type: Literal["learn"]
    cmp_id: int = Field(ge=1, le=MAX_ROW_ID)
    init: Literal["zero", "generalized", "current"] = "zero"
    e_c: EC = None
    max_iterations: MaxIterations = None
    engine: EngineName | None = None


class ExpandJobCreate(BaseModel):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={
            "examples": [{"type": "expand", "robot": "coman_arm", "queries": [[0.14, 0.0]]}]
        },
    )

    type: Literal["expand"]
    robot: str
    queries: Annotated[
        Matrix,
        Field(
            min_length=1,
            max_length=100,
            description="Queries c: (dx, dy[, dz]) [m] goal "
            "offsets, or (dx, dy, duration_s, payload_kg).",
        ),
    ]
    e_c: EC = None
    max_iterations: MaxIterations = None
    engine: EngineName | None = None


JobCreate = Annotated[LearnJobCreate | ExpandJobCreate, Field(discriminator="type")]


class JobAccepted(BaseModel):
    id: int
    status: JobStatusName


class JobPublic(BaseModel):
    id: int
    type: str
    status: JobStatusName
    #: Executions finished, the converging one included.
    iterations_done: int
    e_p: list[float]
    result_cmp_ids: list[int]
    failure_reason: str | None
    params: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobsPublic(BaseModel):
    data: list[JobPublic]
    count: int


class JobIterationPublic(BaseModel):
    iteration: int
    query_index: int
    query_iteration: int
    e_p: float
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: float
    tp_w: Matrix | None
    trajectory: dict[str, Any] | None


class JobIterationsPublic(BaseModel):
    data: list[JobIterationPublic]
    count: int
