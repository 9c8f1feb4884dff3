"""The movement an expand query stands for, and the bounds of what expand can run.

Which space a stored (name, dimension) is lives in ``server.learning.gpr.space``
(``space_for``, ``KNOWN_SPACES``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.demos import REACH_DURATION_S, min_jerk_demo, reach_dmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import (
    GOAL_DURATION_PAYLOAD,
    MAX_PAYLOAD_KG,
    START_GOAL,
    QuerySpace,
    space_for,
)
from server.learning.robots import Robot
from server.learning.validation import FloatArray
from server.learning.workspace import check_movement, start_posture

#: Spaces an expand job can turn a query into a movement for.
EXPANDABLE = ("goal_offset", "goal_duration_payload", "start_goal")


def default_expand_space(dim: int) -> QuerySpace:
    if dim in (2, 3):
        return space_for("goal_offset", dim)
    if dim == 4:
        return GOAL_DURATION_PAYLOAD
    if dim == 6:
        return START_GOAL
    raise InvalidInputError("queries", f"an expand query has 2, 3, 4 or 6 values, got {dim}")


@dataclass(frozen=True)
class QueryMovement:
    """What an expand query stands for: its DMP, the payload [kg] it is learned with, and
    the posture its executions start from (``q0_rad`` Shape (nq,); None: home)."""

    dmp: Dmp
    payload_kg: float
    q0_rad: FloatArray | None = None


#: Bounds of what an expand job can turn into a movement; the request is refused outside.
#: 2 m is beyond either arm of the catalogue (0.4 m and 1.3 m from base to last body); the
#: durations and payloads bracket the protocols' 0.8-1.2 s and 0-1 kg widely.
MAX_GOAL_OFFSET_M = 2.0
DURATION_RANGE_S = (0.1, 60.0)


def check_expand_query(space: QuerySpace, c: FloatArray, field: str = "query") -> None:
    """Raise InvalidInputError naming ``field`` unless ``c`` is a movement expand can run."""
    if space.name not in EXPANDABLE:
        raise InvalidInputError("query_space", f"expand knows {EXPANDABLE}, not {space.name!r}")
    if space.name == "start_goal":
        for part, point in (("start", c[:3]), ("goal", c[3:])):
            distance = float(np.linalg.norm(point))
            if distance > MAX_GOAL_OFFSET_M:
                raise InvalidInputError(
                    field,
                    f"{part} {distance:.3g} m from the base is beyond {MAX_GOAL_OFFSET_M:g} m",
                )
        return
    offset_m = float(np.linalg.norm(c[: 3 if space.name == "goal_offset" else 2]))
    if offset_m > MAX_GOAL_OFFSET_M:
        raise InvalidInputError(
            field, f"goal offset {offset_m:.3g} m is beyond {MAX_GOAL_OFFSET_M:g} m"
        )
    if space.name == "goal_duration_payload":
        duration, payload = float(c[2]), float(c[3])
        lo, hi = DURATION_RANGE_S
        if not lo <= duration <= hi:
            raise InvalidInputError(
                field, f"duration must lie in [{lo:g}, {hi:g}] s, got {duration:g}"
            )
        if not 0.0 <= payload <= MAX_PAYLOAD_KG:
            raise InvalidInputError(
                field, f"payload must lie in [0, {MAX_PAYLOAD_KG:g}] kg, got {payload:g}"
            )


def movement_duration_s(space: QuerySpace, c: FloatArray) -> float:
    """tau [s] of the movement of query ``c`` (one ``check_expand_query`` accepted)."""
    return float(c[2]) if space.name == "goal_duration_payload" else REACH_DURATION_S


def movement_for(robot: Robot, space: QuerySpace, c: FloatArray) -> QueryMovement:
    """The movement of query ``c``: a minimum-jerk reach of REACH_DURATION_S from home by
    the offset (goal_offset, goal_duration_payload: its own duration and payload), or from
    the query's start to its goal, from rest at the start's IK posture (start_goal; an
    unreachable start raises InvalidInputError naming ``queries``)."""
    check_expand_query(space, c, "queries")
    if space.name == "start_goal":
        dmp = _start_goal_dmp(c)
        return QueryMovement(dmp, 0.0, start_posture(robot, dmp.y0).require("queries"))
    offset = np.zeros(3)
    duration_s = movement_duration_s(space, c)
    if space.name == "goal_offset":
        offset[: c.size] = c
        return QueryMovement(reach_dmp(robot, offset, duration_s), 0.0)
    offset[:2] = c[:2]
    return QueryMovement(reach_dmp(robot, offset, duration_s), float(c[3]))


def _start_goal_dmp(c: FloatArray) -> Dmp:
    """The DMP of a min-jerk movement from c[:3] to c[3:] (base frame) [m]."""
    return Dmp.fit(*min_jerk_demo(c[:3], c[3:], REACH_DURATION_S))


def check_reachable_query(robot: Robot, space: QuerySpace, c: FloatArray, field: str) -> None:
    """Raise InvalidInputError naming ``field`` when the arm cannot run a start_goal query's
    movement: its start or the first sample of its path that fails, and why (the other
    spaces start at home; their queries are bounded by :func:`check_expand_query`)."""
    if space.name != "start_goal":
        return
    check = check_movement(robot, _start_goal_dmp(c))  # its start posture, then its path
    if check.failure is not None:
        raise InvalidInputError(
            field, f"{robot.name} cannot run this movement: {check.failure.message()}"
        )


__all__ = [
    "EXPANDABLE",
    "QueryMovement",
    "check_expand_query",
    "check_reachable_query",
    "default_expand_space",
    "movement_duration_s",
    "movement_for",
]
