"""CMP schemas by role: CmpCreate (POST), CmpUpdate (PATCH), CmpPublic / CmpsPublic (reads)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, PlainValidator
from pydantic.json_schema import JsonDict, JsonValue

from db.vocabulary import CmpStatusName, ProvenanceName
from server.api.schemas.common import MAX_ROW_ID, STRICT_INPUT, Int, Matrix, Metadata, Vector
from server.learning.demonstration import MAX_DEMONSTRATIONS
from server.learning.dmp_fit import MAX_WINDOW_S, check_smoothing
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import QUERY_SPACE_NAME_PATTERN

QuerySpace = Annotated[
    str,
    Field(
        pattern=QUERY_SPACE_NAME_PATTERN,
        description="Meaning of the query (e.g. goal_offset); CMPs of one robot and space "
        "share the query dimension.",
    ),
]
Position = Annotated[list[float], Field(min_length=3, max_length=3, description="x, y, z [m]")]
StartQpos = Annotated[
    Vector | None,
    Field(
        max_length=64,
        description="The posture every execution starts from, at rest [rad], one value per "
        "joint: the inverse kinematics of the DMP's start (joint limits kept, redundant "
        "joints resolved toward home). Null on CMPs stored before it existed: computed when "
        "a job runs.",
    ),
]
#: Longest demonstration accepted [samples].
MAX_SAMPLES = 100_000
#: Most samples of all the demonstrations of one CMP together. The fit is one least-squares
#: problem over every sample (and one more per demonstration for its noise estimate), so its
#: time and memory grow with the total, not with the longest: bounded by what one longest
#: demonstration costs (measured here: 100,000 samples at n_basis 500, 78 s and 1.8 GB).
MAX_TOTAL_SAMPLES = MAX_SAMPLES

_DMP_EXAMPLE: JsonDict = {
    "w": [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]],
    "y0": [0.16, -0.14, -0.21],
    "g": [0.26, -0.14, -0.21],
    "tau_s": 1.0,
    "alpha_z": 48.0,
    "beta_z": 12.0,
    "alpha_x": 3.0,
}


class DmpModel(BaseModel):
    """The DMP (eq. 2-6), exactly ``Dmp.to_dict()``: w Shape (3, N), y0/g [m], tau_s [s]."""

    model_config = ConfigDict(**STRICT_INPUT, json_schema_extra={"examples": [_DMP_EXAMPLE]})

    w: Matrix
    y0: Vector
    g: Vector
    tau_s: float
    alpha_z: float
    beta_z: float
    alpha_x: float


class TpModel(BaseModel):
    """The torque primitive (eq. 8-9): w Shape (M joints, N) [N m], tau_s [s], alpha_s."""

    model_config = STRICT_INPUT

    w: Matrix
    tau_s: float
    alpha_s: float


class Demonstration(BaseModel):
    """Absolute end-effector positions in the robot's base frame [m] at ``times`` [s]."""

    model_config = STRICT_INPUT

    times: list[float] = Field(min_length=3, max_length=MAX_SAMPLES)
    positions: list[Position] = Field(min_length=3, max_length=MAX_SAMPLES)


def _smoothing(value: object) -> str | float:
    """The core's rule (``check_smoothing``): one clear error, where a union would give two."""
    try:
        return check_smoothing(value)
    except InvalidInputError as exc:
        raise ValueError(exc.message) from None


Smoothing = Annotated[
    str | float,
    PlainValidator(
        _smoothing,
        json_schema_input_type=Literal["auto", "none"]
        | Annotated[float, Field(gt=0, le=MAX_WINDOW_S)],
    ),
    Field(
        description="How the DMP is fitted to noisy samples. auto (default): least squares on "
        "the positions, nothing differentiated; none: the classic fit on finite differences "
        "(clean, synthetic data; one demonstration only); a number: a Savitzky-Golay window "
        "[s] that smooths the positions before the auto fit."
    ),
]


#: Two recordings of the reach of the first example, at another pace and 1 mm apart.
_TWO_DEMONSTRATIONS: list[JsonValue] = [
    {
        "times": [0.0, 0.25, 0.5, 0.75, 1.0],
        "positions": [
            [0.1596, -0.1387, -0.2062],
            [0.1696, -0.1387, -0.2062],
            [0.2096, -0.1387, -0.2062],
            [0.2496, -0.1387, -0.2062],
            [0.2596, -0.1387, -0.2062],
        ],
    },
    {
        "times": [0.0, 0.3, 0.6, 0.9, 1.2],
        "positions": [
            [0.1596, -0.1387, -0.2062],
            [0.1696, -0.1377, -0.2062],
            [0.2096, -0.1377, -0.2062],
            [0.2496, -0.1377, -0.2062],
            [0.2596, -0.1387, -0.2062],
        ],
    },
]


class CmpCreate(BaseModel):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={
            # Exactly one of the two; the 422 of a body with both or neither names them.
            "oneOf": [{"required": ["demonstration"]}, {"required": ["demonstrations"]}],
            "examples": [
                {
                    "robot": "coman_arm",
                    "name": "reach 10 cm at 0 deg, two recordings",
                    "query": [0.1, 0.0],
                    "query_space": "goal_offset",
                    "demonstrations": _TWO_DEMONSTRATIONS,
                    "smoothing": "auto",
                    "n_basis": 4,
                },
                {
                    "robot": "coman_arm",
                    "name": "reach 10 cm at 0 deg",
                    "query": [0.1, 0.0],
                    "query_space": "goal_offset",
                    "demonstration": {
                        "times": [0.0, 0.25, 0.5, 0.75, 1.0],
                        # from coman_arm's home end effector (every execution starts at
                        # rest at the inverse-kinematics posture of the start)
                        "positions": [
                            [0.1596, -0.1387, -0.2062],
                            [0.1696, -0.1387, -0.2062],
                            [0.2096, -0.1387, -0.2062],
                            [0.2496, -0.1387, -0.2062],
                            [0.2596, -0.1387, -0.2062],
                        ],
                    },
                    "n_basis": 4,
                },
            ],
        },
    )

    robot: str = Field(min_length=1, max_length=64)
    name: str = Field(min_length=1, max_length=200)
    query: Vector = Field(min_length=1, max_length=64, description="the query c")
    query_space: QuerySpace = "custom"
    demonstration: Demonstration | None = Field(
        None, description="One demonstration (give this or demonstrations)."
    )
    demonstrations: list[Demonstration] | None = Field(
        None,
        min_length=1,
        max_length=MAX_DEMONSTRATIONS,
        description="One or more demonstrations of the movement, aligned in time (each onto "
        f"their mean duration) and fitted as one DMP; at most {MAX_TOTAL_SAMPLES} samples in "
        "all.",
    )
    smoothing: Smoothing = "auto"
    n_basis: Int = Field(30, ge=2, le=500, description="number of DMP basis functions N")
    metadata: Metadata = Field(default_factory=dict)

    def recordings(self) -> tuple[str, list[Demonstration]]:
        """(the field that holds them, the demonstrations): InvalidInputError unless
        exactly one of ``demonstration`` and ``demonstrations`` is given, within
        MAX_TOTAL_SAMPLES."""
        if self.demonstration is not None and self.demonstrations is not None:
            raise InvalidInputError(
                "demonstrations", "give demonstration (one) or demonstrations, not both"
            )
        if self.demonstration is not None:
            return "demonstration", [self.demonstration]
        if self.demonstrations is None:
            raise InvalidInputError(
                "demonstrations", "required: one or more demonstrations (or one demonstration)"
            )
        total = sum(len(demo.times) for demo in self.demonstrations)
        if total > MAX_TOTAL_SAMPLES:
            raise InvalidInputError(
                "demonstrations",
                f"{total} samples in all; at most {MAX_TOTAL_SAMPLES} (resample the recordings)",
            )
        return "demonstrations", list(self.demonstrations)


class CmpUpdate(BaseModel):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={"examples": [{"name": "reach, renamed", "version": 1}]},
    )

    name: str | None = Field(None, min_length=1, max_length=200)
    metadata: Metadata | None = None
    version: Int = Field(
        ge=1, le=MAX_ROW_ID, description="the version the change is based on (409 if stale)"
    )


class FitModel(BaseModel):
    """How the DMP fits its demonstrations, exactly ``FitReport.to_dict()`` [m]: residual of
    every sample, the noise the fit assumed, and per demonstration its mean and largest
    distance from the fitted path (large: the demonstrations disagree) and its duration."""

    model_config = STRICT_INPUT

    smoothing: Literal["auto", "none"] | float
    n_demonstrations: Int
    n_samples: Int
    residual_rms_m: float
    residual_max_m: float
    noise_rms_m: float
    spread_mean_m: Vector
    spread_max_m: Vector
    durations_s: Vector


class CmpPublic(BaseModel):
    id: int
    robot: str
    name: str
    query_space: str
    query: Vector
    status: CmpStatusName
    provenance: ProvenanceName
    version: int
    dmp: DmpModel
    fit: FitModel | None = Field(
        None,
        description="how the DMP fits its demonstrations; null for CMPs stored before "
        "fits were reported, made by an expand job, or imported without one",
    )
    tp: TpModel | None
    gains: dict[str, float | str] | None = Field(
        description="impedance gains, learning settings and engine the TP was learned with"
    )
    e_p: float | None = Field(description="last verified summed tracking error (eq. 14) [m]")
    mean_error_m: float | None
    source_job_id: int | None
    start_qpos: StartQpos
    metadata: dict[str, object]
    created_at: datetime
    updated_at: datetime


class CmpsPublic(BaseModel):
    data: list[CmpPublic]
    count: int = Field(description="number of CMPs matching the filters (all pages)")


class TrajectoryPublic(BaseModel):
    """The DMP's desired motion from the demonstration's start, sampled every ``dt`` [s]."""

    times: Vector = Field(description="[s], Shape (n,)")
    positions: Matrix = Field(description="p_d [m], Shape (n, 3), base frame")
    velocities: Matrix = Field(description="p_dot_d [m/s], Shape (n, 3)")
