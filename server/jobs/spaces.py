"""Query spaces by their stored name and dimension, and the movement a query stands for."""

from __future__ import annotations

import numpy as np

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import (
    GOAL_DURATION_PAYLOAD,
    GOAL_OFFSET_2D,
    GOAL_OFFSET_3D,
    QuerySpace,
)
from server.learning.protocols.setup import REACH_DURATION_S, reach_dmp
from server.learning.robots import Robot
from server.learning.validation import FloatArray

KNOWN = {(s.name, s.n_dims): s for s in (GOAL_OFFSET_2D, GOAL_OFFSET_3D, GOAL_DURATION_PAYLOAD)}
#: Spaces an expand job can turn a query into a movement for.
EXPANDABLE = ("goal_offset", "goal_duration_payload")


def space_for(name: str, dim: int) -> QuerySpace:
    """The known space of that name and dimension, else a generic one (c0, c1, ...)."""
    return KNOWN.get((name, dim)) or QuerySpace(name, tuple(f"c{i}" for i in range(dim)))


def default_expand_space(dim: int) -> QuerySpace:
    if dim in (2, 3):
        return KNOWN[("goal_offset", dim)]
    if dim == 4:
        return GOAL_DURATION_PAYLOAD
    raise InvalidInputError("queries", f"an expand query has 2, 3 or 4 values, got {dim}")


def movement_for(robot: Robot, space: QuerySpace, c: FloatArray) -> tuple[Dmp, float]:
    """(DMP, payload [kg]) of query ``c``: a minimum-jerk reach from home by the offset."""
    if space.name not in EXPANDABLE:
        raise InvalidInputError("query_space", f"expand knows {EXPANDABLE}, not {space.name!r}")
    offset = np.zeros(3)
    if space.name == "goal_offset":
        offset[: c.size] = c
        return reach_dmp(robot, offset, REACH_DURATION_S), 0.0
    offset[:2] = c[:2]
    duration, payload = float(c[2]), float(c[3])
    if duration <= 0.0 or payload < 0.0:
        raise InvalidInputError("queries", "duration must be > 0 s and payload >= 0 kg")
    return reach_dmp(robot, offset, duration), payload
