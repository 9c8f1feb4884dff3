"""Job admission: what POST /jobs refuses before a job is queued, and the job's row.

A job is refused now, with a 422 naming the field or a 409, rather than failing minutes
later in a worker: an expand query no movement can be made of (or, in ``start_goal``, whose
start or path the arm cannot reach), a CMP movement too long to run or that the arm cannot
run from its start posture, a TP to start from or CMPs to generalize from that are not
stored. What is admitted is written as a queued job (not committed: the caller
commits, then hands the job to a runner).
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
from server.jobs.spaces import (
    DURATION_RANGE_S,
    check_expand_query,
    check_reachable_query,
    default_expand_space,
)
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import space_for
from server.learning.robots import Robot
from server.learning.workspace import check_movement

#: The longest movement a learn or evaluate job runs [s], as for expand queries.
MAX_JOB_MOVEMENT_S = DURATION_RANGE_S[1]
#: How a learn job's TP starts (POST /jobs ``init``).
InitName = Literal["zero", "generalized", "current"]
#: The robot of a name: ``load_robot`` of ``server.learning.robots`` or the API's registry.
RobotLoader = Callable[[str], Robot]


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
    checked = []
    for i, query in enumerate(queries):  # refused now, not when the job runs
        field = f"queries.{i}"
        c = space.validate_query(query, field)
        check_expand_query(space, c, field)
        checked.append((c, field))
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
    _check_movement(load_robot(cmp.robot), cmp, dmp)
    if kind == "learn":
        _check_init(database, cmp, init)
    return repo.create_job(session, type=kind, params={**params, "robot": cmp.robot})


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
