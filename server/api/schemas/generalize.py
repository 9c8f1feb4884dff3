"""POST /generalize: GeneralizeRequest in, GeneralizationPublic out (eq. 15-16)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from server.api.schemas.cmps import DmpModel, QuerySpace, TpModel
from server.api.schemas.common import STRICT_INPUT, Matrix, Vector


class GeneralizeRequest(BaseModel):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={
            "examples": [{"robot": "coman_arm", "query": [0.13, 0.05], "persist": False}]
        },
    )

    robot: str = Field(min_length=1, max_length=64)
    query: Vector = Field(min_length=1, max_length=64, description="the query c")
    query_space: QuerySpace | None = Field(
        None,
        description="default: the robot's only space with learned CMPs, else the one whose "
        "dimension matches the query",
    )
    persist: bool = Field(
        False, description="store the estimate as an untrained CMP (provenance generalized)"
    )
    name: str | None = Field(
        None, min_length=1, max_length=200, description="name of the stored CMP (persist)"
    )


class DmpStd(BaseModel):
    """Predictive std of the DMP fields, in their units (w: forcing term, g/y0 [m], tau [s])."""

    w: Matrix
    g: Vector
    y0: Vector
    tau_s: float


class TpStd(BaseModel):
    """Predictive std of the TP: w [N m] Shape (M, N), tau_s [s]."""

    w: Matrix
    tau_s: float


class CmpStdPublic(BaseModel):
    """``CmpStd.to_dict()``: zero where all examples agree."""

    dmp: DmpStd
    tp: TpStd


class GeneralizationPublic(BaseModel):
    robot: str
    query_space: str = Field(description="the space generalized over")
    query: Vector
    dmp: DmpModel
    tp: TpModel
    std: CmpStdPublic
    std_scalar: float = Field(
        description="normalised latent std: ~0 at a learned query, -> prior (1) far from all"
    )
    n_examples: int = Field(description="learned CMPs the estimate is based on")
    id: int | None = Field(None, description="id of the stored CMP (persist only)")
