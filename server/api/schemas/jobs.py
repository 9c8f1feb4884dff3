"""Job schemas by role: LearnJobCreate / ExpandJobCreate (POST, both with the
LearningOptions), JobPublic / JobsPublic."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

# FINISHED_JOB_STATUSES: re-exported for the client, which imports the schemas only
from db.vocabulary import FINISHED_JOB_STATUSES as FINISHED_JOB_STATUSES
from db.vocabulary import ExpandOutcomeName, JobStatusName
from server.api.schemas.common import INTEGRAL, MAX_ROW_ID, STRICT_INPUT, Int, Matrix

EngineName = Annotated[
    Literal["exact", "reference"],
    Field(
        description="exact (default): eq. 7 and eq. 10-13 every control step, movements "
        "batched on mujoco.batch; reference: the same loop on plain MuJoCo, one simulation "
        "at a time (a cross-check)."
    ),
]
PresetName = Annotated[
    Literal["default", "paper"],
    Field(
        description="Learning settings. paper: the paper's lambda = 0.995, P_0 = 1 and "
        "beta_t / alpha_t = 0.5 s, with alpha_t = r K_p for the robot's rate r. default "
        "(when omitted): the same method and values except lambda = 0.999 per 1 ms step and "
        "its own r; a job's params record the values used. alpha_t, beta_t, lambda and p0 "
        "override single values."
    ),
]
AlphaT = Annotated[float | None, Field(ge=0, le=1e7, description="alpha_t of eq. 13 [N/m]")]
BetaT = Annotated[float | None, Field(ge=0, le=1e7, description="beta_t of eq. 13 [N s/m]")]
Lambda = Annotated[
    float | None, Field(gt=0, le=1, description="forgetting factor lambda of eq. 11")
]
P0 = Annotated[float | None, Field(gt=0, le=1e6, description="initial covariance P_0 (eq. 11)")]
LearnInContact = Annotated[
    bool | None,
    Field(
        description="true (default): eq. 10 learns on every step, as in the paper. false "
        "(opt-in, a deviation): in each execution it stops at the first step that ends with "
        "the robot touching the scene, so the TP learns the free-space part only (for scenes "
        "with contact: a TP learned on a table otherwise learns to push into it).",
    ),
]
AntiWindup = Annotated[
    bool | None,
    Field(
        description="The engine's rule at a saturated motor. true (the default preset's; a "
        "deviation that acts only when a motor saturates): a joint whose command is beyond "
        "its motor's limit learns none of the push the motor cannot give, and no TP weight "
        "grows past the limit. false (the paper preset's): eq. 10 as written.",
    ),
]
GainFloor = Annotated[
    bool | None,
    Field(
        description="Opt-in, a deviation: the engine's floor of one execution's eq. 10 gain. "
        "true: each basis's gains summed over an execution are lifted to at least K_p / "
        "alpha_t, so an execution still moves the TP by the impedance's own torque at the "
        "error once eq. 11 has averaged over past executions (small reaches held by joint "
        "friction converge; docs/decisions/execution-gain-floor.md). false or absent (every "
        "preset's): eq. 10-11 as written.",
    ),
]
EC = Annotated[
    float | None,
    Field(
        gt=0,
        description="e_c of eq. 14: threshold on e_p, the summed error [m]. "
        "Default: 1 mm mean error per step. At most 0.1 m per step (e_c / L, L the "
        "movement's steps): a larger one is refused, as the learner would refuse it.",
    ),
]
MaxIterations = Annotated[int | None, Field(ge=1, le=100), INTEGRAL]
#: The most queries of an expand job learned side by side (one batch of the engine).
MAX_BATCH_SIZE = 64


class LearningOptions(BaseModel):
    """The learning settings of a learn or an expand job, all optional; a job's params
    record those given (under these names: ``lambda``, not ``lambda_``).

    The job reads them back as ``server.jobs.learning_options.JobLearningOptions``, whose
    LEARNING_OPTION_KEYS are these fields' names (tests/jobs/test_learning_options.py).
    """

    model_config = ConfigDict(**STRICT_INPUT)

    e_c: EC = None
    max_iterations: MaxIterations = None
    engine: EngineName | None = None
    preset: PresetName | None = None
    alpha_t: AlphaT = None
    beta_t: BetaT = None
    lambda_: Lambda = Field(default=None, alias="lambda")
    p0: P0 = None
    learn_in_contact: LearnInContact = None
    anti_windup: AntiWindup = None
    gain_floor: GainFloor = None


# A job's own fields are in a base of their own only so that they come first in the body's
# schema, before the learning options: pydantic orders fields from the last base to the class.
class _LearnJobTarget(BaseModel):
    type: Literal["learn"]
    cmp_id: Int = Field(ge=1, le=MAX_ROW_ID)
    init: Literal["zero", "generalized", "current"] = "zero"


class LearnJobCreate(LearningOptions, _LearnJobTarget):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={"examples": [{"type": "learn", "cmp_id": 1, "init": "zero"}]},
    )


class EvaluateJobCreate(BaseModel):
    """Replay a stored CMP once with its TP fixed (no learning)."""

    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={"examples": [{"type": "evaluate", "cmp_id": 1}]},
    )

    type: Literal["evaluate"]
    cmp_id: Int = Field(ge=1, le=MAX_ROW_ID)
    engine: EngineName | None = None
    payload_kg: float | None = Field(
        default=None,
        ge=0,
        le=50,
        description="End-effector payload [kg]; default: the CMP's own (0 if it has none).",
    )


class _ExpandJobTarget(BaseModel):
    type: Literal["expand"]
    robot: str
    queries: Annotated[
        Matrix,
        Field(
            min_length=1,
            max_length=1000,
            description="Queries c: (dx, dy[, dz]) [m] goal offsets from home (goal_offset), "
            "(dx, dy, duration_s, payload_kg) (goal_duration_payload), or (start x, y, z, goal "
            "x, y, z) [m] in the base frame (start_goal: each execution starts at rest at the "
            "start's inverse-kinematics posture; a start or path the arm cannot reach is "
            "refused, naming the query).",
        ),
    ]
    batch_size: Int = Field(
        default=1,
        ge=1,
        le=MAX_BATCH_SIZE,
        description="Queries per round. 1 (default): the paper's sequential expansion, each "
        "query generalized from every CMP stored before it. B > 1 (a deviation, opt-in): "
        "rounds of up to B consecutive queries of one payload are generalized from the same "
        "database and learned side by side in one batch of the engine, so queries of one "
        "round do not see each other's CMPs (on an empty database the whole first round "
        "starts from zero TPs), for less wall time.",
    )


class ExpandJobCreate(LearningOptions, _ExpandJobTarget):
    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={
            "examples": [{"type": "expand", "robot": "coman_arm", "queries": [[0.14, 0.0]]}]
        },
    )


class _HardwareJobTarget(BaseModel):
    type: Literal["hardware"]
    cmp_id: Int = Field(ge=1, le=MAX_ROW_ID)
    init: Literal["zero", "current"] = "zero"
    mode: Literal["on_robot", "between_executions"] = Field(
        default="on_robot",
        description="on_robot (default, the paper's): the robot's runtime applies eq. 10-13 "
        "at every step. between_executions (a deviation, for controllers that only play a "
        "torque table): the robot plays the TP and the service applies eq. 10-11 over each "
        "posted log (which then needs q and q_dot).",
    )


class HardwareJobCreate(LearningOptions, _HardwareJobTarget):
    """Learn the CMP's TP on a robot: the job waits until a robot client claims it
    (POST /jobs/{id}/claim), then takes one posted log per execution."""

    model_config = ConfigDict(
        **STRICT_INPUT,
        json_schema_extra={"examples": [{"type": "hardware", "cmp_id": 1, "init": "current"}]},
    )


JobCreate = Annotated[
    LearnJobCreate | ExpandJobCreate | EvaluateJobCreate | HardwareJobCreate,
    Field(discriminator="type"),
]


class JobAccepted(BaseModel):
    id: int
    status: JobStatusName


class QueryResultPublic(BaseModel):
    """How one query of an expand job ended."""

    index: int = Field(description="Position of the query in the job's queries.")
    outcome: ExpandOutcomeName = Field(
        description="stored_generalized: the GPR estimate met e_c at once (0 iterations)"
    )
    cmp_id: int | None
    iterations: int = Field(description="Learning executions (the paper's I).")
    executions: int = Field(description="Every execution, fixed-TP checks included.")
    initial_mean_error_m: float | None = Field(description="[m]; None if not finite")
    final_mean_error_m: float | None = Field(description="[m]; None if not finite")
    reason: str | None = Field(description="Why the query failed.")
    excluded_other_model: int = Field(
        default=0,
        description="Learned CMPs of the robot the GPR left out: learned on another model "
        "(their gains record's model_sha256 is not the robot's).",
    )


class JobPublic(BaseModel):
    id: int
    type: str
    status: JobStatusName
    #: Executions finished, the converging one included.
    iterations_done: int
    e_p: list[float]
    result_cmp_ids: list[int]
    #: Expand jobs: one entry per finished query; empty for other jobs.
    query_results: list[QueryResultPublic]
    failure_reason: str | None
    params: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None


class JobsPublic(BaseModel):
    data: list[JobPublic]
    count: int


class JobIterationMetrics(BaseModel):
    """One execution's metrics: a ``JobIterationRecord``'s columns, 1:1 (the data of the
    SSE ``iteration`` event)."""

    # The metric names are db.iteration.METRIC_FIELDS (tests/db/test_iteration.py holds them).

    model_config = ConfigDict(from_attributes=True)

    iteration: int
    query_index: int
    query_iteration: int
    e_p: float
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: float
    peak_contact_force_n: float = Field(description="[N]; 0 without contact")


class JobIterationPublic(JobIterationMetrics):
    tp_w: Matrix | None
    #: ``db.iteration.IterationTrajectory.to_dict()`` as the row holds it (passed through).
    trajectory: dict[str, Any] | None = Field(
        description="The execution's path and curves; null unless asked for (?include=trajectory)"
    )


class JobIterationsPublic(BaseModel):
    data: list[JobIterationPublic]
    count: int
