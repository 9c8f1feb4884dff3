"""The movement an expand query stands for, and the bounds of what expand can run.

Which space a stored (name, dimension) is lives in ``server.learning.gpr.space``
(``space_for``, ``KNOWN_SPACES``).
"""

from __future__ import annotations

import numpy as np

from server.learning.demos import REACH_DURATION_S, reach_dmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import (
    GOAL_DURATION_PAYLOAD,
    MAX_PAYLOAD_KG,
    QuerySpace,
    space_for,
)
from server.learning.robots import Robot
from server.learning.validation import FloatArray

#: Spaces an expand job can turn a query into a movement for.
EXPANDABLE = ("goal_offset", "goal_duration_payload")


def default_expand_space(dim: int) -> QuerySpace:
    if dim in (2, 3):
        return space_for("goal_offset", dim)
    if dim == 4:
        return GOAL_DURATION_PAYLOAD
    raise InvalidInputError("queries", f"an expand query has 2, 3 or 4 values, got {dim}")


#: Bounds of what an expand job can turn into a movement; the request is refused outside.
#: 2 m is beyond either arm of the catalogue (0.4 m and 1.3 m from base to last body); the
#: durations and payloads bracket the protocols' 0.8-1.2 s and 0-1 kg widely.
MAX_GOAL_OFFSET_M = 2.0
DURATION_RANGE_S = (0.1, 60.0)


def check_expand_query(space: QuerySpace, c: FloatArray, field: str = "query") -> None:
    """Raise InvalidInputError naming ``field`` unless ``c`` is a movement expand can run."""
    if space.name not in EXPANDABLE:
        raise InvalidInputError("query_space", f"expand knows {EXPANDABLE}, not {space.name!r}")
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
    return REACH_DURATION_S if space.name == "goal_offset" else float(c[2])


def movement_for(robot: Robot, space: QuerySpace, c: FloatArray) -> tuple[Dmp, float]:
    """(DMP, payload [kg]) of query ``c``: a minimum-jerk reach from home by the offset."""
    check_expand_query(space, c, "queries")
    offset = np.zeros(3)
    duration_s = movement_duration_s(space, c)
    if space.name == "goal_offset":
        offset[: c.size] = c
        return reach_dmp(robot, offset, duration_s), 0.0
    offset[:2] = c[:2]
    return reach_dmp(robot, offset, duration_s), float(c[3])


__all__ = [
    "EXPANDABLE",
    "check_expand_query",
    "default_expand_space",
    "movement_duration_s",
    "movement_for",
]
