"""The job function: run one learn or expand job against the database, start to finish."""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from db.engine import Database
from db.errors import RecordNotFoundError
from db.models import CmpRecord, CmpStatus, JobStatus, Provenance
from db.repository.cmp_queries import get_cmp
from db.repository.cmps import cmp_value, create_cmp, set_learned_state
from db.repository.jobs import add_query_result, claim_job, finish_job, get_job
from db.repository.robots import ensure_robot
from db.robot_models import DatabaseRobots
from db.vocabulary import ExpandOutcome
from server import logs
from server.jobs.gains import gains_record
from server.jobs.gpr_examples import learned_examples, regressing_with, select_examples
from server.jobs.learning_options import DEFAULT_MEAN_ERROR_M, JobLearningOptions
from server.jobs.progress import JobCancelledError, Progress
from server.jobs.rounds import (
    EngineByPayload,
    QueryOutcome,
    RoundQuery,
    persisted_queries,
    run_round,
)
from server.jobs.spaces import default_expand_space, movement_for
from server.learning.cmp import Cmp
from server.learning.errors import CmpError
from server.learning.expansion import rounds
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import QuerySpace, payload_kg, space_for
from server.learning.learner import IterationLog, LearningConfig, learn
from server.learning.params import LearningParams
from server.learning.robots import Robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan
from server.learning.validation import FloatArray
from server.learning.warm_start import warm_start_p0
from server.learning.workspace import start_posture

log = logging.getLogger(__name__)


def run_job(
    database: Database | str,
    job_id: int,
    *,
    worker: str | None = None,
    should_abort: Callable[[], bool] | None = None,
) -> str:
    """Claim job ``job_id`` and run it; returns its final status (or "not claimed")."""
    db = Database.connect(database) if isinstance(database, str) else database
    worker = worker or f"embedded:{os.getpid()}"
    token = logs.job_id.set(str(job_id))  # every line logged while it runs names the job
    try:
        with db.transaction() as session:
            if not claim_job(session, job_id=job_id, worker=worker):
                log.info("job %s: not claimed (another worker has it)", job_id)
                return "not claimed"
        progress = Progress.resume(db, job_id, should_abort or (lambda: False))
        try:
            with db.read() as session:
                job = get_job(session, job_id=job_id)
                kind, params = job.type, dict(job.params)
            log.info("job %s: %s started on %s", job_id, kind, worker)
            if kind == "learn":
                status, reason, ids = _learn_job(db, job_id, params, progress)
            elif kind == "evaluate":
                status, reason, ids = _evaluate_job(db, params, progress)
            else:
                status, reason, ids = _expand_job(db, job_id, params, progress)
        except JobCancelledError:
            status, reason, ids = JobStatus.CANCELLED, "cancelled", None
        except CmpError as exc:  # bad input discovered at run time: a clear failure
            status, reason, ids = JobStatus.FAILED, str(exc), None
        except RecordNotFoundError as exc:  # its CMP was deleted before or while it ran
            status, reason, ids = JobStatus.FAILED, f"{exc} (deleted while the job ran)", None
        except Exception as exc:  # never leave a job "running" behind
            log.exception("job %s crashed", job_id)
            status, reason, ids = JobStatus.FAILED, f"internal error: {exc!r}", None
        with db.transaction() as session:
            finish_job(session, job_id=job_id, status=status, reason=reason, result_cmp_ids=ids)
        log.info("job %s: %s%s", job_id, status.value, f" ({reason})" if reason else "")
        return status.value
    finally:
        logs.job_id.reset(token)
        if isinstance(database, str):
            db.close()


def job_learning_params(robot: Robot, options: JobLearningOptions) -> LearningParams:
    """The job's learning settings: its preset (default ``default``) and any value it sets."""
    return options.learning_params(robot)


def _engine(robot: Robot, learning: LearningParams, payload_kg: float = 0.0) -> PerStepEngine:
    return make_engine(
        robot,
        learning.engine,
        learning=learning.gains,
        payload_kg=payload_kg,
        learn_in_contact=learning.learn_in_contact,
        anti_windup=learning.anti_windup,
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


def _learn_job(
    db: Database, job_id: int, params: dict[str, Any], progress: Progress
) -> tuple[JobStatus, str | None, list[int] | None]:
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
    with _engine(robot, learning, payload) as engine:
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
    with db.transaction() as session:
        current = get_cmp(session, cmp_id=cmp_id)  # its latest version (a PATCH may have run)
        if (
            init == "current"
            and result.iterations > 0
            and current.provenance == Provenance.GENERALIZED
        ):
            provenance = Provenance.LEARNED_FROM_GENERALIZED  # a generalized TP, learned on
        set_learned_state(
            session,
            cmp_id=cmp_id,
            expected_version=current.version,
            tp=result.tp,
            gains=gains_record(robot.gains["low"], learning, robot.model_sha256),
            e_p=result.final.e_p,
            mean_error_m=result.final.mean_error_m,
            status=CmpStatus.LEARNED,
            provenance=provenance,
            source_job_id=job_id,
        )
    return JobStatus.SUCCEEDED, None, [cmp_id]


def _evaluate_job(
    db: Database, params: dict[str, Any], progress: Progress
) -> tuple[JobStatus, str | None, list[int] | None]:
    """One execution of a stored CMP with its TP fixed: its e_p, errors and path."""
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
    with _engine(robot, learning, payload) as engine:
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


def _expand_job(
    db: Database, job_id: int, params: dict[str, Any], progress: Progress
) -> tuple[JobStatus, str | None, list[int] | None]:
    """Rounds of ``batch_size`` queries (1: the paper's sequential expansion), each round
    generalized from the CMPs stored before it and learned side by side (``rounds``)."""
    robot = DatabaseRobots(db).load_robot(params["robot"])
    options = JobLearningOptions.from_params(params)
    learning = job_learning_params(robot, options)
    queries = [np.asarray(q, dtype=float) for q in params["queries"]]
    space = default_expand_space(queries[0].size)
    batch_size = int(params.get("batch_size") or 1)
    with db.read() as session:
        job = get_job(session, job_id=job_id)
        # Resume goes on after the last finished query (jobs from before query_results
        # had only result_cmp_ids, and stopped at the first failure).
        done = len(job.query_results) if job.query_results else len(job.result_cmp_ids)
    resumed = persisted_queries(db, job_id, first_query=done) if params.get("resume") else {}

    def query(index: int) -> RoundQuery:
        movement = movement_for(robot, space, queries[index])
        plan = ExecutionPlan(movement.dmp, robot.timestep_s, q0_rad=movement.q0_rad)
        config = options.learning_config(plan.n_steps, learning)
        return RoundQuery(index, queries[index], plan, movement.payload_kg, config)

    members_of = rounds(
        map(query, range(done, len(queries))), batch_size, key=lambda q: q.engine_key
    )
    with EngineByPayload(lambda payload: _engine(robot, learning, payload)) as engine_for:
        for members in members_of:
            selection = select_examples(db, robot=robot.name, space=space)
            if selection.other_model:
                log.info(
                    "job %s: %d learned CMP(s) of %s left out of the GPR: learned on another "
                    "model than %s", job_id, selection.other_model, robot.name,
                    robot.model_sha256[:12],
                )  # fmt: skip
            snapshot = regressing_with(selection.examples, members[0].plan)
            engine = engine_for(members[0].payload_kg)
            outcomes = run_round(engine, space, members, snapshot, resumed, progress)
            # A round's results are committed together: a resumed job starts at a round.
            with db.transaction() as session:
                for outcome in outcomes:
                    _store_outcome(
                        session, job_id, robot, space, learning, outcome, selection.other_model
                    )
    with db.read() as session:
        job = get_job(session, job_id=job_id)
        ids, results = list(job.result_cmp_ids), list(job.query_results)
    return _expand_status(results), _expand_reason(results), ids


def _store_outcome(
    session: Session,
    job_id: int,
    robot: Robot,
    space: QuerySpace,
    learning: LearningParams,
    outcome: QueryOutcome,
    other_model: int = 0,
) -> None:
    """The query's result, and its CMP when it has one (the next queries go on either way).
    ``other_model``: learned CMPs the GPR left out, learned on another model of the robot."""
    query, result = outcome.query, outcome.result
    excluded = {"excluded_other_model": other_model} if other_model else {}
    if outcome.tp is None:
        log.info("job %s: query %d failed (%s)", job_id, query.index, result.stop_reason)
        reason = result.stop_reason
        failed: dict[str, Any] = {
            "outcome": ExpandOutcome.FAILED.value,
            "cmp_id": None,
            "reason": reason,
            **excluded,
        }
        add_query_result(session, job_id=job_id, result=_finite({**outcome.summary(), **failed}))
        return
    # The robot's row may not exist yet: an expand job can be a fresh database's first request.
    ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=robot.joint_names)
    meta = {
        "query_space": space.to_dict(),
        "n_examples": outcome.n_examples,
        "payload_kg": query.payload_kg,
    }
    new = create_cmp(
        session,
        robot=robot.name,
        name=f"expand-{job_id}-{query.index}",
        cmp=Cmp(dmp=query.plan.dmp, tp=outcome.tp, c=query.c, metadata=meta),
        query_space=space.name,
        provenance=outcome.provenance,
        status=CmpStatus.LEARNED,
        start_qpos=query.plan.start_qpos(robot),
        gains=gains_record(robot.gains["low"], learning, robot.model_sha256),
        e_p=result.final.e_p,
        mean_error_m=result.final.mean_error_m,
        source_job_id=job_id,
    )
    kind = (
        ExpandOutcome.STORED_GENERALIZED
        if outcome.provenance == Provenance.GENERALIZED
        else ExpandOutcome.LEARNED
    ).value
    stored = {"outcome": kind, "cmp_id": new.id, "reason": None, **excluded}
    add_query_result(session, job_id=job_id, result=_finite({**outcome.summary(), **stored}))


def _expand_status(results: list[dict[str, Any]]) -> JobStatus:
    """succeeded: every query has a CMP; partial: some do; failed: none does."""
    failed = sum(1 for r in results if r["outcome"] == ExpandOutcome.FAILED)
    if failed == 0:
        return JobStatus.SUCCEEDED
    return JobStatus.FAILED if failed == len(results) else JobStatus.PARTIAL


def _expand_reason(results: list[dict[str, Any]]) -> str | None:
    failed = [r for r in results if r["outcome"] == ExpandOutcome.FAILED]
    if not failed:
        return None
    first = failed[0]
    return (
        f"{len(failed)} of {len(results)} queries failed (query {first['index']}: "
        f"{first['reason']}); see query_results"
    )


def _finite(result: dict[str, Any]) -> dict[str, Any]:
    """A diverged execution's error can be inf or NaN: stored as None, never as NaN."""
    return {
        key: (None if isinstance(v, float) and not np.isfinite(v) else v)
        for key, v in result.items()
    }
