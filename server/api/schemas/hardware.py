"""Hardware jobs' robot-side schemas (issue 24): the claim, the execution to run, the log
a robot posts after it and the service's reply."""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

from db.vocabulary import JobStatusName
from server.api.schemas.common import STRICT_INPUT, Int, Matrix
from server.api.schemas.transfer import CmpExport

#: The most control steps of one posted execution: 60 s at 1 kHz.
MAX_STEPS = 60_000
Claim = Annotated[str, Field(min_length=8, max_length=200, description="The claim's token.")]
Series = Annotated[list[float], Field(min_length=2, max_length=MAX_STEPS)]
Rows = Annotated[list[list[float]], Field(min_length=2, max_length=MAX_STEPS)]


class HardwareClaim(BaseModel):
    model_config = ConfigDict(**STRICT_INPUT)

    client: str = Field(
        default="robot",
        min_length=1,
        max_length=80,
        description="The robot client's name; its identity is '<key name>/<client>'.",
    )


class HardwareClaimed(BaseModel):
    job_id: int
    claim: str = Field(description="Send it with every later request of this job.")
    client: str


class HardwareClaimHeld(BaseModel):
    model_config = ConfigDict(**STRICT_INPUT)

    claim: Claim


class HardwareExecution(BaseModel):
    """What the robot runs next (``done``: nothing; the job has ended)."""

    job_id: int
    status: JobStatusName
    done: bool
    sequence: int = Field(description="Send it with the execution's log.")
    mode: str
    learn: bool = Field(description="Whether the runtime applies eq. 10-13 at every step.")
    learning_execution: bool = Field(description="False: a check with the TP's weights fixed.")
    w: Matrix = Field(description="TP weights to start from, Shape (M, N) [N m].")
    covariance: list[float] = Field(description="Eq. 11's P per basis to start from, (N,).")
    n_basis: int
    alpha_s: float
    tau_s: float
    dt_s: float = Field(description="The control period the execution runs at [s].")
    n_steps: int = Field(description="L of eq. 14: the steps the log must hold.")
    e_c: float = Field(description="e_c of eq. 14 [m].")
    start_qpos: list[float] = Field(description="The posture it starts from, at rest [rad].")
    gains: dict[str, Any] = Field(description="Eq. 7 gains and eq. 11, 13 settings.")
    cmp: CmpExport


class HardwareLog(BaseModel):
    """One execution's log, every step of it (L samples), base frame."""

    model_config = ConfigDict(**STRICT_INPUT)

    claim: Claim
    sequence: Int = Field(ge=0, le=10_000)
    times_s: Series
    p_m: Rows = Field(description="Actual end-effector position [m], Shape (L, 3).")
    p_d_m: Rows = Field(description="Desired position p_d [m], Shape (L, 3).")
    e_p: float = Field(description="Eq. 14 over the execution [m].")
    w_end: Matrix = Field(description="TP weights at the end, Shape (M, N) [N m].")
    q: Rows | None = Field(default=None, description="[rad], Shape (L, M)")
    q_dot: Rows | None = Field(default=None, description="[rad/s], Shape (L, M)")
    contact_force_n: Series | None = None
    tau_nm: Rows | None = Field(default=None, description="Commanded torque [N m], (L, M)")


class HardwareLogResult(BaseModel):
    sequence: int
    stored: bool = Field(description="False: a retried POST; nothing was stored again.")
    e_p: float | None
    status: JobStatusName
    done: bool
    next_sequence: int
    learn_next: bool
    reason: str | None
