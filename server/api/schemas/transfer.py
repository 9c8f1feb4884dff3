"""The CMP exchange format of GET /cmps/{id}/export and POST /cmps/import.

Version 1, one JSON object::

    {"schema_version": 1, "robot": str, "name": str, "query_space": str,
     "query": [float, ...], "dmp": {Dmp.to_dict()}, "fit": {FitReport.to_dict()} | null,
     "tp": {TorquePrimitive.to_dict()} | null,
     "gains": {str: float} | null, "e_p": float | null, "mean_error_m": float | null,
     "status": "untrained" | "learned", "provenance": str, "metadata": {...},
     "start_qpos": [float, ...] | null}

``start_qpos`` (added within version 1, optional on import): the posture the CMP's
executions start from [rad]; computed from the DMP's start y0 when absent or null (null
when the arm cannot reach y0). One given must reach y0 within 0.1 mm.

Floats are written as the shortest decimal that reads back to the same float64, so
export -> import -> export reproduces every number bit for bit. An imported CMP gets a new
id and version 1 and the provenance ``imported``; everything else is kept as written.
``fit`` (how the DMP fits its demonstrations) may be left out: files written before it was
exported, and CMPs without one, import with none.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, Field

from server.api.schemas.cmps import (
    CmpStatusName,
    DmpModel,
    FitModel,
    ProvenanceName,
    QuerySpace,
    StartQpos,
    TpModel,
)
from server.api.schemas.common import STRICT_INPUT, Metadata, Vector

SCHEMA_VERSION: Literal[1] = 1


class CmpExport(BaseModel):
    model_config = STRICT_INPUT

    schema_version: Literal[1] = Field(description="version of this format")
    robot: str = Field(min_length=1, max_length=64)
    name: str = Field(min_length=1, max_length=200)
    query_space: QuerySpace
    query: Vector = Field(min_length=1, max_length=64)
    dmp: DmpModel
    fit: FitModel | None = None
    tp: TpModel | None
    gains: dict[str, float | str] | None = None
    e_p: float | None = None
    mean_error_m: float | None = None
    status: CmpStatusName = "untrained"
    provenance: ProvenanceName = Field(
        "imported", description="where the exported CMP came from (informational on import)"
    )
    metadata: Metadata = Field(default_factory=dict)
    start_qpos: StartQpos = None
