"""Expand jobs: rounds of queries, each generalized from the CMPs stored before it and
learned; a query's CMP and its result are stored in one transaction of the run."""

from __future__ import annotations

import logging
from functools import partial
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from db.models import CmpStatus, JobStatus, Provenance
from db.repository.cmps import create_cmp
from db.repository.jobs import add_query_result, get_job
from db.repository.robots import ensure_robot
from db.robot_models import DatabaseRobots
from db.vocabulary import ExpandOutcome
from server.jobs.claim import JobRun
from server.jobs.gains import gains_record
from server.jobs.gpr_examples import ExampleReader, regressing_with
from server.jobs.learn_job import Outcome, job_engine, job_learning_params
from server.jobs.learning_options import JobLearningOptions
from server.jobs.progress import Progress
from server.jobs.rounds import (
    EngineByPayload,
    QueryOutcome,
    RoundQuery,
    persisted_queries,
    run_round,
)
from server.jobs.spaces import default_expand_space, movement_for
from server.learning.cmp import Cmp
from server.learning.expansion import rounds
from server.learning.gpr.space import QuerySpace
from server.learning.params import LearningParams
from server.learning.robots import Robot
from server.learning.sim.plan import ExecutionPlan

log = logging.getLogger(__name__)


def expand_job(run: JobRun, params: dict[str, Any], progress: Progress) -> Outcome:
    """Rounds of ``batch_size`` queries (1: the paper's sequential expansion), each round
    generalized from the CMPs stored before it and learned side by side (``rounds``)."""
    db, job_id = run.database, run.job_id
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
    reader = ExampleReader(db, robot=robot.name, space=space)
    with EngineByPayload(lambda payload: job_engine(robot, learning, payload)) as engine_for:
        for members in members_of:
            selection = reader.select()
            if selection.other_model:
                log.info(
                    "job %s: %d learned CMP(s) of %s left out of the GPR: learned on another "
                    "model than %s", job_id, selection.other_model, robot.name,
                    robot.model_sha256[:12],
                )  # fmt: skip
            snapshot = regressing_with(selection.examples, members[0].plan)
            engine = engine_for(members[0].payload_kg)
            outcomes = run_round(engine, space, members, snapshot, resumed, progress)
            # A round's results are committed together, and only while this run holds the
            # job (a run that woke after a takeover stores no second CMP for a query):
            # a resumed job starts at a round.
            other_model = selection.other_model
            run.write(partial(_store_round, job_id, robot, space, learning, outcomes, other_model))
    with db.read() as session:
        job = get_job(session, job_id=job_id)
        ids, results = list(job.result_cmp_ids), list(job.query_results)
    return _expand_status(results), _expand_reason(results), ids


def _store_round(
    job_id: int,
    robot: Robot,
    space: QuerySpace,
    learning: LearningParams,
    outcomes: list[QueryOutcome],
    other_model: int,
    session: Session,
) -> None:
    for outcome in outcomes:
        _store_outcome(session, job_id, robot, space, learning, outcome, other_model)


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
