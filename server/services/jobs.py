"""Job admission: what POST /jobs refuses before a job is queued, and the job's row.

A job is refused now, with a 422 naming the field or a 409, rather than failing minutes
later in a worker: an expand query no movement can be made of (or, in ``start_goal``, whose
start or path the arm cannot reach), a CMP movement too long to run or that the arm cannot
run from its start posture, learning options the core refuses (its own rules:
``LearningParams`` and, per movement, ``LearningConfig``, built here as the worker builds
them), a TP to start from or CMPs to generalize from that are not stored. What is admitted
is written as a queued job (not committed: the caller commits, then hands the job to a
runner).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any, Literal

from sqlalchemy.orm import Session

from db.engine import Database
from db.models import CmpRecord, JobRecord
from db.repository import jobs as repo
from db.repository.cmp_queries import get_cmp
from server.jobs.gpr_examples import learned_examples
from server.jobs.learning_options import JobLearningOptions
from server.jobs.spaces import (
    DURATION_RANGE_S,
    check_expand_query,
    check_reachable_query,
    default_expand_space,
    movement_duration_s,
)
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import space_for
from server.learning.learner import MAX_MEAN_ERROR_M
from server.learning.robots import Robot
from server.learning.sim.plan import plan_steps
from server.learning.workspace import check_movement

#: The longest movement a learn or evaluate job runs [s], as for expand queries.
MAX_JOB_MOVEMENT_S = DURATION_RANGE_S[1]
#: How a learn job's TP starts (POST /jobs ``init``).
InitName = Literal["zero", "generalized", "current"]
#: The robot of a name: ``load_robot`` of ``server.learning.robots`` or the API's registry.
RobotLoader = Callable[[str], Robot]
#: The core's names of the learning options that differ from the job's (POST /jobs).
_OPTION_FIELDS = {"learning.alpha_t": "alpha_t", "learning.beta_t": "beta_t"}


class JobConflictError(Exception):
    """What is stored cannot give the job asked for: no TP to start from, or no learned
    CMPs to generalize from (409)."""


def create_expand_job(
    session: Session,
    load_robot: RobotLoader,
    *,
    robot: str,
    queries: Sequence[Sequence[float]],
    params: Mapping[str, Any],
) -> JobRecord:
    """A queued expand job of ``robot`` (its registered name goes into the params) if every
    query is a movement an expand job can make; InvalidInputError("robot"/"queries.i")
    else. ``params``: the request as the job stores it."""
    arm = load_robot(robot)
    dims = {len(q) for q in queries}
    if len(dims) != 1:
        raise InvalidInputError("queries", "all queries need the same dimension")
    space = default_expand_space(dims.pop())  # validates the dimension
    durations: dict[float, str] = {}  # each movement duration, and its first query
    checked = []
    for i, query in enumerate(queries):  # refused now, not when the job runs
        field = f"queries.{i}"
        c = space.validate_query(query, field)
        check_expand_query(space, c, field)
        durations.setdefault(movement_duration_s(space, c), f"query {i}'s movement")
        checked.append((c, field))
    check_learning_options(arm, params, {where: tau for tau, where in durations.items()})
    for c, field in checked:  # after the cheap checks: about 20 ms a start_goal query
        check_reachable_query(arm, space, c, field)
    return repo.create_job(session, type="expand", params={**params, "robot": arm.name})


def create_cmp_job(
    session: Session,
    database: Database,
    load_robot: RobotLoader,
    *,
    kind: Literal["learn", "evaluate"],
    cmp_id: int,
    init: InitName = "zero",
    params: Mapping[str, Any],
) -> JobRecord:
    """A queued learn or evaluate job of CMP ``cmp_id`` (its robot goes into the params) if
    the CMP can give it: RecordNotFoundError, InvalidInputError("cmp_id") or
    JobConflictError else. ``init`` is a learn job's; ``params``: the request as stored."""
    cmp = get_cmp(session, cmp_id=cmp_id)
    dmp = Dmp.from_dict(cmp.dmp)
    if dmp.tau_s > MAX_JOB_MOVEMENT_S:  # memory and time grow with it: 120 s took 384 MB
        raise InvalidInputError(
            "cmp_id",
            f"cmp {cmp.id}'s movement lasts {dmp.tau_s:.4g} s; a job runs movements of at "
            f"most {MAX_JOB_MOVEMENT_S:g} s",
        )
    robot = load_robot(cmp.robot)
    _check_movement(robot, cmp, dmp)
    if kind == "learn":
        check_learning_options(robot, params, {f"cmp {cmp.id}'s movement": dmp.tau_s})
        _check_init(database, cmp, init)
    return repo.create_job(session, type=kind, params={**params, "robot": cmp.robot})


def check_learning_options(
    robot: Robot, params: Mapping[str, Any], movements_s: Mapping[str, float]
) -> None:
    """Refuse the learning options of ``params`` that the core would refuse in the worker:
    InvalidInputError naming the job's field (``e_c``, ``p0``, ``lambda``, ``alpha_t``...).
    ``movements_s``: each movement the job learns (a name for the message) -> tau [s]; e_c
    is checked as the mean e_c / L of eq. 14 over each one's L steps."""
    options = JobLearningOptions.from_params(params)
    try:
        learning = options.learning_params(robot)
        for where, tau_s in movements_s.items():
            n_steps = plan_steps(tau_s, robot.timestep_s)
            try:
                options.learning_config(n_steps, learning)
            except InvalidInputError as exc:
                if exc.field != "mean_error_m" or options.e_c is None:
                    raise
                raise InvalidInputError(
                    "e_c",
                    f"e_c / L must lie in (0, {MAX_MEAN_ERROR_M:g}] m, the mean error per step "
                    f"of eq. 14: {options.e_c:g} m over {where}'s L = {n_steps} steps is "
                    f"{options.e_c / n_steps:.3g} m per step",
                ) from None
    except InvalidInputError as exc:
        raise InvalidInputError(_OPTION_FIELDS.get(exc.field, exc.field), exc.message) from None


def _check_movement(robot: Robot, cmp: CmpRecord, dmp: Dmp) -> None:
    """Refuse a CMP whose path the arm cannot follow from its start posture (the stored
    one; computed from y0 for a CMP stored before start postures): it could never converge.
    The message names the first sample of the path that fails, and why."""
    try:
        check = check_movement(robot, dmp, q_start=cmp.start_qpos)
    except InvalidInputError as exc:  # a stored posture that does not fit the robot
        raise InvalidInputError("cmp_id", f"cmp {cmp.id}'s {exc}") from None
    if check.failure is not None:
        raise InvalidInputError(
            "cmp_id",
            f"{robot.name} cannot run cmp {cmp.id}'s movement from its start posture: "
            f"{check.failure.message()}",
        )


def _check_init(database: Database, cmp: CmpRecord, init: InitName) -> None:
    """Refuse a learn job whose initial TP is not there: the CMP's own, or a generalized
    one (which needs learned CMPs of its robot and space besides this one)."""
    if init == "current" and cmp.tp is None:
        raise JobConflictError(
            f"cmp {cmp.id} has no TP to start from: use init 'zero' or 'generalized'"
        )
    if init == "generalized":
        space = space_for(cmp.query_space, cmp.query_dim)
        if not learned_examples(database, robot=cmp.robot, space=space, exclude_id=cmp.id):
            raise JobConflictError(
                f"no learned CMPs of robot {cmp.robot!r} in query "
                f"space {cmp.query_space!r} to generalize from"
            )
