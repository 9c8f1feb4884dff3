"""Learn and evaluate jobs: one CMP's TP learned (eq. 10-14), or replayed with it fixed."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from db.models import CmpRecord, CmpStatus, JobStatus, Provenance
from db.repository.cmp_queries import get_cmp
from db.repository.cmps import cmp_value, set_learned_state
from db.robot_models import DatabaseRobots
from server.jobs.claim import JobRun
from server.jobs.gains import gains_record
from server.jobs.gpr_examples import learned_examples
from server.jobs.learning_options import DEFAULT_MEAN_ERROR_M, JobLearningOptions
from server.jobs.progress import Progress
from server.jobs.rounds import persisted_queries
from server.learning.cmp import Cmp
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import payload_kg, space_for
from server.learning.learner import IterationLog, LearningConfig, learn
from server.learning.params import LearningParams
from server.learning.robots import Robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan
from server.learning.validation import FloatArray
from server.learning.warm_start import warm_start_p0
from server.learning.workspace import start_posture

#: How a job function ends: the job's status, its reason, the CMPs it produced.
Outcome = tuple[JobStatus, str | None, list[int] | None]


def job_learning_params(robot: Robot, options: JobLearningOptions) -> LearningParams:
    """The job's learning settings: its preset (default ``default``) and any value it sets."""
    return options.learning_params(robot)


def job_engine(robot: Robot, learning: LearningParams, payload_kg: float = 0.0) -> PerStepEngine:
    return make_engine(
        robot,
        learning.engine,
        learning=learning.gains,
        payload_kg=payload_kg,
        learn_in_contact=learning.learn_in_contact,
        anti_windup=learning.anti_windup,
        gain_floor=learning.gain_floor,
    )


def _start(robot: Robot, cmp: Cmp, stored: list[float] | None) -> FloatArray:
    """Where the CMP's executions start: its stored start posture, or (a CMP stored before
    start postures) the IK posture of its DMP's start."""
    if stored is not None:
        return np.asarray(stored, dtype=np.float64)
    return start_posture(robot, cmp.dmp.y0).require("cmp.dmp.y0")


def _recorder(
    progress: Progress, query_index: int, plan: ExecutionPlan
) -> Callable[[int, int, IterationLog], None]:
    def on_iteration(_plan_index: int, _iteration: int, entry: IterationLog) -> None:
        progress.record(query_index, plan, entry)

    return on_iteration


def learn_job(run: JobRun, params: dict[str, Any], progress: Progress) -> Outcome:
    """Learn the TP of CMP ``params["cmp_id"]`` and store it (eq. 10-14)."""
    db, job_id = run.database, run.job_id
    cmp_id = int(params["cmp_id"])
    with db.read() as session:
        record: CmpRecord = get_cmp(session, cmp_id=cmp_id)
        cmp = cmp_value(record)
        robot_name, space_name = record.robot, record.query_space
        start_qpos = record.start_qpos
    robot = DatabaseRobots(db).load_robot(robot_name)  # built in, or the model stored in db
    options = JobLearningOptions.from_params(params)
    learning = job_learning_params(robot, options)
    n_basis = cmp.tp.n_basis if cmp.tp else 30
    plan = ExecutionPlan(
        cmp.dmp, robot.timestep_s, n_basis=n_basis, q0_rad=_start(robot, cmp, start_qpos)
    )
    init = params.get("init", "zero")
    persisted = persisted_queries(db, job_id).get(0) if params.get("resume") else None
    tp0 = None if persisted is None else persisted.tp
    # Resumed: the persisted TP is checked first, as a warm start is. The RLS covariance P
    # died with the worker, and a learning execution with a fresh P_0 from a nearly learned
    # TP could run away (a 40 s reach killed during its check diverged on takeover); when
    # the kill came during the check, this redoes exactly that check.
    check_first = tp0 is not None
    ratio = 1.0  # GPR's variance ratio of a generalized start; 1: P_0 as for a cold one
    if tp0 is None:
        if init == "current" and cmp.tp is not None:
            tp0 = cmp.tp
        elif init == "generalized":
            space = space_for(space_name, cmp.c.size)
            examples = learned_examples(db, robot=robot_name, space=space, exclude_id=cmp_id)
            estimate = GprModel.fit(examples, space).predict(cmp.c)
            assert estimate.cmp.tp is not None  # learned examples always have a TP
            tp0, check_first, ratio = estimate.cmp.tp, True, estimate.variance_ratio
        else:
            tp0 = plan.zero_tp(robot.dof)
    tp0 = plan.retime(tp0)
    # the payload the CMP is for (its query's, in a space with one): the TP learns to hold it
    payload = payload_kg(space_for(space_name, cmp.c.size), cmp.c, cmp.metadata)
    config = options.learning_config(plan.n_steps, learning, progress.iteration)
    with job_engine(robot, learning, payload) as engine:
        (result,) = learn(
            engine,
            [plan],
            [tp0],
            config,
            check_first=check_first,
            initial_p0=[warm_start_p0(ratio, config, plan)],
            iter_callback=_recorder(progress, 0, plan),
        )
    if not result.converged:
        return JobStatus.FAILED, result.stop_reason, None
    provenance = {
        "zero": Provenance.ZERO,
        "generalized": Provenance.GENERALIZED
        if result.iterations == 0
        else Provenance.LEARNED_FROM_GENERALIZED,
    }.get(init)

    def store(session: Session) -> None:  # only while this run holds the job
        current = get_cmp(session, cmp_id=cmp_id)  # its latest version (a PATCH may have run)
        learned_from = provenance
        if (
            init == "current"
            and result.iterations > 0
            and current.provenance == Provenance.GENERALIZED
        ):
            learned_from = Provenance.LEARNED_FROM_GENERALIZED  # a generalized TP, learned on
        set_learned_state(
            session,
            cmp_id=cmp_id,
            expected_version=current.version,
            tp=result.tp,
            gains=gains_record(robot.gains["low"], learning, robot.model_sha256),
            e_p=result.final.e_p,
            mean_error_m=result.final.mean_error_m,
            status=CmpStatus.LEARNED,
            provenance=learned_from,
            source_job_id=job_id,
        )

    run.write(store)
    return JobStatus.SUCCEEDED, None, [cmp_id]


def evaluate_job(run: JobRun, params: dict[str, Any], progress: Progress) -> Outcome:
    """One execution of a stored CMP with its TP fixed: its e_p, errors and path."""
    db = run.database
    cmp_id = int(params["cmp_id"])
    with db.read() as session:
        record: CmpRecord = get_cmp(session, cmp_id=cmp_id)
        cmp = cmp_value(record)
        space = space_for(record.query_space, record.query_dim)
        start_qpos = record.start_qpos
    robot = DatabaseRobots(db).load_robot(record.robot)
    learning = job_learning_params(robot, JobLearningOptions.from_params(params))  # its engine
    payload = params.get("payload_kg")  # the request's (the schema bounds it), else the CMP's
    payload = payload_kg(space, cmp.c, cmp.metadata) if payload is None else float(payload)
    n_basis = cmp.tp.n_basis if cmp.tp is not None else 30
    q0 = _start(robot, cmp, start_qpos)
    plan = ExecutionPlan(cmp.dmp, robot.timestep_s, n_basis=n_basis, q0_rad=q0)
    tp = plan.retime(cmp.tp) if cmp.tp is not None else plan.zero_tp(robot.dof)
    config = LearningConfig(mean_error_m=DEFAULT_MEAN_ERROR_M, max_iterations=1)
    with job_engine(robot, learning, payload) as engine:
        (result,) = learn(
            engine,
            [plan],
            [tp],
            config,
            check_first=True,
            iter_callback=_recorder(progress, 0, plan),
        )
    if not result.final.is_finite():
        return JobStatus.FAILED, result.stop_reason, None
    return JobStatus.SUCCEEDED, None, [cmp_id]
