"""Hardware jobs (issue 24): a CMP learned on the user's own robot, execution by execution.

A job waits until a robot client claims it (a token, kept as its hash). For each execution
the client fetches what to run (``next_execution``), runs it in its own loop
(``cmpdb.runtime``) and posts its log (``record_execution``), which is stored as an
iteration row like a simulated job's; eq. 14 and the fixed-TP check (``learning.hardware
.judge``) decide what follows. A log is idempotent per sequence number. A client silent
for longer than the timeout leaves its job interrupted (``interrupt_silent``), resumable.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import secrets
from collections.abc import Iterator, Mapping
from datetime import timedelta
from typing import Any, Literal

import numpy as np
from sqlalchemy.orm import Session

from db.base import utcnow
from db.engine import Database
from db.hardware_models import HardwareSessionRecord
from db.models import CmpRecord, CmpStatus, JobRecord, JobStatus, Provenance
from db.repository import hardware as repo
from db.repository.cmp_queries import get_cmp
from db.repository.cmps import set_learned_state
from db.repository.jobs import JobStateError, finish_job, get_job
from server.jobs.gains import gains_record
from server.jobs.learning_options import JobLearningOptions
from server.learning.dmp import Dmp
from server.learning.hardware import covariance_after, judge
from server.learning.learner import LearningConfig
from server.learning.params import LearningParams
from server.learning.robots import Robot
from server.learning.sim.plan import ExecutionPlan
from server.learning.tp import ALPHA_S, TorquePrimitive
from server.services.hardware_log import ExecutionReport, between_executions_weights
from server.services.jobs import JobConflictError, RobotLoader, check_learning_options

ModeName = Literal["on_robot", "between_executions"]
#: A TP's bases when the CMP has none yet (the learn jobs' default).
DEFAULT_N_BASIS = 30


class ClaimError(Exception):
    """The request's claim token does not hold the job (another client's, or none)."""


def _digest(value: str) -> str:
    return hashlib.sha256(value.encode()).hexdigest()


def create_hardware_job(
    session: Session,
    load_robot: RobotLoader,
    *,
    cmp_id: int,
    init: Literal["zero", "current"],
    mode: ModeName,
    params: Mapping[str, Any],
) -> JobRecord:
    """A waiting hardware job on CMP ``cmp_id``, its learning options checked as a learn
    job's; JobConflictError when ``init`` is "current" and the CMP has no TP."""
    cmp = get_cmp(session, cmp_id=cmp_id)
    dmp = Dmp.from_dict(cmp.dmp)
    robot = load_robot(cmp.robot)
    check_learning_options(robot, params, {f"cmp {cmp.id}'s movement": dmp.tau_s})
    plan = _plan(robot, cmp, dmp)
    if init == "current":
        if cmp.tp is None:
            raise JobConflictError(f"cmp {cmp.id} has no TP to start from: use init 'zero'")
        w = plan.retime(TorquePrimitive.from_dict(cmp.tp)).w
    else:
        w = plan.zero_tp(robot.dof).w
    stored = {**params, "robot": cmp.robot, "mode": mode, "init": init}
    return repo.create_hardware_job(session, params=stored, mode=mode, w=w.tolist())


def _plan(robot: Robot, cmp: CmpRecord, dmp: Dmp) -> ExecutionPlan:
    n_basis = TorquePrimitive.from_dict(cmp.tp).n_basis if cmp.tp else DEFAULT_N_BASIS
    q0 = None if cmp.start_qpos is None else np.asarray(cmp.start_qpos, dtype=np.float64)
    return ExecutionPlan(dmp, robot.timestep_s, n_basis=n_basis, q0_rad=q0)


def claim_job(session: Session, *, job_id: int, client: str) -> str:
    """Claim waiting job ``job_id`` for ``client``; returns the token later requests show."""
    token = secrets.token_urlsafe(24)
    repo.claim(session, job_id=job_id, client=client, claim_sha256=_digest(token))
    return token


@contextlib.contextmanager
def _held(
    session: Session, job_id: int, claim: str
) -> Iterator[tuple[JobRecord, HardwareSessionRecord]]:
    """The job and its robot side when ``claim`` holds it, for one request of its client.

    The client is heard from when the request arrives and again when its reply is ready: the
    robot waits for that reply, so its silence counts from it. A request that takes longer
    than the timeout (a slow replay, a loaded host) must not leave its job interrupted."""
    robot_side = repo.get_session(session, job_id=job_id)
    if robot_side.claim_sha256 is None or not secrets.compare_digest(
        robot_side.claim_sha256, _digest(claim)
    ):
        raise ClaimError(f"this claim does not hold job {job_id} (claim it first)")
    job = get_job(session, job_id=job_id)
    robot_side.last_seen_at = utcnow()
    if job.status == JobStatus.RUNNING.value and job.cancel_requested:
        finish_job(session, job_id=job_id, status=JobStatus.CANCELLED, reason="cancelled")
    try:
        yield job, robot_side
    finally:
        robot_side.last_seen_at = utcnow()


class _JobSetting:
    """What every execution of one job shares: robot, plan, learning settings and e_c."""

    def __init__(self, session: Session, load_robot: RobotLoader, job: JobRecord) -> None:
        self.cmp = get_cmp(session, cmp_id=int(job.params["cmp_id"]))
        self.robot = load_robot(self.cmp.robot)
        self.plan = _plan(self.robot, self.cmp, Dmp.from_dict(self.cmp.dmp))
        options = JobLearningOptions.from_params(job.params)
        self.learning: LearningParams = options.learning_params(self.robot)
        self.config: LearningConfig = options.learning_config(self.plan.n_steps, self.learning)
        self.e_c_m = self.config.e_c(self.plan)
        self.mode: ModeName = job.params.get("mode", "on_robot")
        self.gains = gains_record(self.robot.gains["low"], self.learning, self.robot.model_sha256)


def next_execution(
    session: Session, load_robot: RobotLoader, *, job_id: int, claim: str
) -> dict[str, Any]:
    """What the client runs next: the sequence number, whether its runtime learns, the TP
    weights, the gains and learning settings, e_c; ``done`` once the job has ended."""
    with _held(session, job_id, claim) as (job, robot_side):
        return _next_spec(session, load_robot, job, robot_side)


def _next_spec(
    session: Session, load_robot: RobotLoader, job: JobRecord, robot_side: HardwareSessionRecord
) -> dict[str, Any]:
    setting = _JobSetting(session, load_robot, job)
    plan = setting.plan
    return {
        "job_id": job.id,
        "status": job.status,
        "done": job.status != JobStatus.RUNNING.value,
        "sequence": robot_side.next_sequence,
        "mode": setting.mode,
        # between executions the robot only plays the TP: the service learns from its log
        "learn": robot_side.learn_next and setting.mode == "on_robot",
        "learning_execution": robot_side.learn_next,
        "w": robot_side.w,
        "covariance": _covariance(robot_side, setting),
        "n_basis": plan.n_basis,
        "alpha_s": plan.alpha_s,
        "tau_s": plan.tau_s,
        "dt_s": plan.dt_s,
        "n_steps": plan.n_steps,
        "e_c": setting.e_c_m,
        "start_qpos": plan.start_qpos(setting.robot).tolist(),
        "gains": setting.gains,
        "cmp_id": setting.cmp.id,
    }


def record_execution(
    session: Session, load_robot: RobotLoader, *, job_id: int, claim: str, body: Mapping[str, Any]
) -> dict[str, Any]:
    """Store one posted execution (the route's validated body) and decide what follows.

    A retried POST of the last sequence gets the same reply and stores nothing; an older
    one stores nothing either; a sequence ahead of the next is a JobStateError (409)."""
    with _held(session, job_id, claim) as (job, robot_side):
        return _record(session, load_robot, job, robot_side, body)


def _record(
    session: Session,
    load_robot: RobotLoader,
    job: JobRecord,
    robot_side: HardwareSessionRecord,
    body: Mapping[str, Any],
) -> dict[str, Any]:
    job_id = job.id
    sequence = int(body["sequence"])
    digest = _digest(json.dumps(body, sort_keys=True, default=str))
    if sequence < robot_side.next_sequence:
        if sequence == robot_side.next_sequence - 1 and robot_side.last_reply is not None:
            if robot_side.last_digest != digest:
                raise JobStateError(
                    job_id, job.status, f"sequence {sequence} was stored with another log"
                )
            return {**robot_side.last_reply, "stored": False}
        return _reply(job, robot_side, sequence, stored=False)
    if sequence > robot_side.next_sequence:
        raise JobStateError(
            job_id, job.status, f"the next execution is sequence {robot_side.next_sequence}"
        )
    if job.status != JobStatus.RUNNING.value:  # ended meanwhile (cancelled): nothing stored
        return _reply(job, robot_side, sequence, stored=False)
    setting = _JobSetting(session, load_robot, job)
    report = ExecutionReport.from_body(body, setting.plan, setting.robot.dof)
    learned = robot_side.learn_next
    w_ran = np.asarray(robot_side.w, dtype=np.float64)
    w_next = w_ran
    P = np.asarray(_covariance(robot_side, setting))
    if learned and setting.mode == "on_robot":
        w_next = report.w_end_nm
        robot_side.covariance = covariance_after(
            P, setting.plan.schedule(setting.learning.lam)
        ).tolist()
    elif learned:
        w_next, P_next = between_executions_weights(
            report, setting.robot, setting.plan, setting.learning, w_ran, P
        )
        robot_side.covariance = P_next.tolist()
    history = [*_e_p_series(session, job_id), report.e_p]
    flags = [*_learned_series(session, job_id), learned]  # the check rule reads past checks
    verdict = judge(history, flags, setting.e_c_m, setting.config)
    converged = verdict.outcome == "converged"
    report.store(
        session,
        job_id=job_id,
        iteration=sequence,
        plan=setting.plan,
        w_ran=w_ran,
        w_next=w_next,
        learned=learned,
        met=report.e_p < setting.e_c_m,
        converged=converged,
    )
    robot_side.next_sequence = sequence + 1
    robot_side.w = w_next.tolist()
    robot_side.learn_next = verdict.learn_next
    if converged:
        _store_cmp(session, job, robot_side, setting, report, w_ran)
    elif verdict.outcome == "failed":
        finish_job(session, job_id=job_id, status=JobStatus.FAILED, reason=verdict.reason)
    reply = _reply(job, robot_side, sequence, stored=True, e_p=report.e_p, reason=verdict.reason)
    robot_side.last_digest, robot_side.last_reply = digest, reply
    session.flush()
    return reply


def _covariance(robot_side: HardwareSessionRecord, setting: _JobSetting) -> list[float]:
    """Eq. 11's P per basis that the next execution starts from (P_0 before the first)."""
    return robot_side.covariance or [setting.learning.p0] * setting.plan.n_basis


def _e_p_series(session: Session, job_id: int) -> list[float]:
    from db.repository.jobs import e_p_series

    return e_p_series(session, job_id=job_id)


def _learned_series(session: Session, job_id: int) -> list[bool]:
    from db.repository.jobs import learned_series

    return learned_series(session, job_id=job_id)


def _reply(
    job: JobRecord,
    robot_side: HardwareSessionRecord,
    sequence: int,
    *,
    stored: bool,
    e_p: float | None = None,
    reason: str | None = None,
) -> dict[str, Any]:
    return {
        "sequence": sequence,
        "stored": stored,
        "e_p": e_p,
        "status": job.status,
        "done": job.status != JobStatus.RUNNING.value,
        "next_sequence": robot_side.next_sequence,
        "learn_next": robot_side.learn_next,
        "reason": reason or job.failure_reason,
    }


def _store_cmp(
    session: Session,
    job: JobRecord,
    robot_side: HardwareSessionRecord,
    setting: _JobSetting,
    report: ExecutionReport,
    w_ran: np.ndarray,
) -> None:
    """The TP whose fixed-weight execution met e_c, on the CMP, learned on hardware."""
    cmp = get_cmp(session, cmp_id=setting.cmp.id)
    record = set_learned_state(
        session,
        cmp_id=cmp.id,
        expected_version=cmp.version,
        tp=TorquePrimitive(w=w_ran, tau_s=setting.plan.tau_s, alpha_s=ALPHA_S),
        gains=setting.gains,
        e_p=report.e_p,
        mean_error_m=report.e_p / setting.plan.n_steps,
        status=CmpStatus.LEARNED,
        provenance=Provenance.LEARNED_ON_HARDWARE,
        source_job_id=job.id,
    )
    record.meta = {
        **record.meta,
        "learned_on_hardware": {
            "job_id": job.id,
            "client": robot_side.client,
            "mode": setting.mode,
            "executions": robot_side.next_sequence,
        },
    }
    finish_job(session, job_id=job.id, status=JobStatus.SUCCEEDED, result_cmp_ids=[cmp.id])


def interrupt_silent(database: Database, *, timeout_s: float) -> list[int]:
    """Running hardware jobs whose client was silent for ``timeout_s`` become interrupted
    (cancelled, if a cancel was asked for); returns their ids."""
    with database.transaction() as session:
        ids = repo.silent_jobs(session, seen_before=utcnow() - timedelta(seconds=timeout_s))
        for job_id in ids:
            job = get_job(session, job_id=job_id)
            if job.cancel_requested:
                finish_job(session, job_id=job_id, status=JobStatus.CANCELLED, reason="cancelled")
                continue
            finish_job(
                session,
                job_id=job_id,
                status=JobStatus.INTERRUPTED,
                reason=f"the robot client sent nothing for {timeout_s:g} s; POST .../resume "
                "and claim it again to continue",
            )
    return ids


def resume(session: Session, *, job_id: int) -> JobRecord:
    """An interrupted hardware job back to waiting. It goes on as it was: the service holds
    the weights and eq. 11's covariance of the last stored execution, so a new client starts
    where the lost one stood (an execution it did not post counts for nothing)."""
    return repo.reopen(session, job_id=job_id, check_first=False)
