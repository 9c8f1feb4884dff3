"""Query spaces: what the query c of eq. 15-16 means, so CMPs of different meaning never mix.

A CMP's query lives in a named space whose dimension names carry their units. Two spaces are
the same only if name *and* dimensions agree: ``goal_offset`` in 2-D and in 3-D are different
spaces. A CMP may record its space in ``metadata["query_space"]`` (the name, or the full
``to_dict()`` form); the GPR fit refuses an example that records another space.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from server.learning.cmp import MAX_ABS_QUERY
from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, bounded_array

#: Metadata key under which a CMP names its query space.
QUERY_SPACE_KEY = "query_space"
#: A query space's name, everywhere it is taken (API, database, library): 1-64 characters.
QUERY_SPACE_NAME_PATTERN = r"^[a-z][a-z0-9_]{0,63}$"
_NAME = re.compile(QUERY_SPACE_NAME_PATTERN)


@dataclass(frozen=True)
class QuerySpace:
    """A named query space; ``dims`` are dimension names with a unit suffix (``dx_m``)."""

    name: str
    dims: tuple[str, ...]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not _NAME.match(self.name):
            raise InvalidInputError("query_space.name", f"must match {_NAME.pattern}")
        dims = tuple(self.dims)
        if not dims:
            raise InvalidInputError("query_space.dims", "needs at least one dimension")
        for dim in dims:
            if not isinstance(dim, str) or not _NAME.match(dim):
                raise InvalidInputError("query_space.dims", f"bad dimension name {dim!r}")
        if len(set(dims)) != len(dims):
            raise InvalidInputError("query_space.dims", f"repeated dimension in {dims}")
        object.__setattr__(self, "dims", dims)

    @property
    def n_dims(self) -> int:
        return len(self.dims)

    def validate_query(self, query: ArrayLike, field: str = "query") -> FloatArray:
        """``query`` as a finite array within +-MAX_ABS_QUERY. Shape (n_dims,)."""
        return bounded_array(field, query, (self.n_dims,), MAX_ABS_QUERY, "")

    def check_recorded(self, metadata: Mapping[str, Any], field: str) -> None:
        """Raise if ``metadata`` records a query space other than this one."""
        recorded = metadata.get(QUERY_SPACE_KEY)
        if recorded is None:
            return
        if isinstance(recorded, str):
            same = recorded == self.name
        elif isinstance(recorded, Mapping):
            same = (
                recorded.get("name") == self.name and tuple(recorded.get("dims", ())) == self.dims
            )
        else:
            same = False
        if not same:
            raise InvalidInputError(field, f"query space {recorded!r} is not {self.to_dict()}")

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "dims": list(self.dims)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> QuerySpace:
        for key in ("name", "dims"):
            if key not in data:
                raise InvalidInputError(f"query_space.{key}", "missing")
        return cls(name=data["name"], dims=tuple(data["dims"]))


#: Goal offset in the plane of the reach protocol, relative to the start [m].
GOAL_OFFSET_2D = QuerySpace("goal_offset", ("dx_m", "dy_m"))
#: Goal offset in 3-D [m].
GOAL_OFFSET_3D = QuerySpace("goal_offset", ("dx_m", "dy_m", "dz_m"))
#: Goal offset [m], movement duration [s] and added end-effector payload [kg].
GOAL_DURATION_PAYLOAD = QuerySpace(
    "goal_duration_payload", ("dx_m", "dy_m", "duration_s", "payload_kg")
)
#: Where the movement starts and where it ends, both in the robot's base frame [m]: GPR
#: generalizes over the start too (its executions start at the start's IK posture).
START_GOAL = QuerySpace(
    "start_goal", ("start_x_m", "start_y_m", "start_z_m", "goal_x_m", "goal_y_m", "goal_z_m")
)
#: The spaces whose dimensions have names, by (name, dimension): the one list of them that
#: the API, the jobs and the database's rows (which store name and dimension only) share.
KNOWN_SPACES: Mapping[tuple[str, int], QuerySpace] = {
    (space.name, space.n_dims): space
    for space in (GOAL_OFFSET_2D, GOAL_OFFSET_3D, GOAL_DURATION_PAYLOAD, START_GOAL)
}


#: Metadata key of the end-effector payload a CMP runs with [kg], for spaces without a
#: ``payload_kg`` dimension (expand jobs record it in every CMP they store).
PAYLOAD_KEY = "payload_kg"
#: The heaviest payload a query or a CMP may name [kg]: beyond what either arm can lift, so a
#: bound on nonsense, not on strong robots.
MAX_PAYLOAD_KG = 50.0


def payload_kg(space: QuerySpace, c: ArrayLike, metadata: Mapping[str, Any]) -> float:
    """The payload a CMP of ``space`` with query ``c`` runs with [kg]: the query's
    ``payload_kg`` dimension where the space has one, else ``metadata["payload_kg"]``, else 0.
    Raises InvalidInputError naming ``query`` or ``metadata.payload_kg`` unless it is a finite
    number in [0, MAX_PAYLOAD_KG]."""
    if PAYLOAD_KEY in space.dims:
        field, value = "query", np.asarray(c, dtype=np.float64)[space.dims.index(PAYLOAD_KEY)]
    else:
        field, value = f"metadata.{PAYLOAD_KEY}", metadata.get(PAYLOAD_KEY, 0.0)
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InvalidInputError(field, f"a payload must be a number [kg], got {value!r}")
    kg = float(value)
    if not 0.0 <= kg <= MAX_PAYLOAD_KG:  # NaN fails this too
        raise InvalidInputError(
            field, f"payload must lie in [0, {MAX_PAYLOAD_KG:g}] kg, got {kg:g}"
        )
    return kg


def check_known_dimension(name: str, dim: int, field: str = "query") -> None:
    """Raise if ``name`` is a known space's name and no known space of it has ``dim``
    dimensions (``goal_duration_payload`` with a 2-D query would start a space of its own
    whose dimensions are c0, c1 and lock the name to it)."""
    shapes = [space for (known, _), space in KNOWN_SPACES.items() if known == name]
    if shapes and all(space.n_dims != dim for space in shapes):
        expected = " or ".join(f"{space.n_dims} ({', '.join(space.dims)})" for space in shapes)
        raise InvalidInputError(field, f"query space {name!r} has {expected} dimensions, got {dim}")


def space_for(name: str, dim: int) -> QuerySpace:
    """The space of a stored (name, dimension): a known one, else dimensions c0, c1, ..."""
    known = KNOWN_SPACES.get((name, dim))
    return known if known is not None else QuerySpace(name, tuple(f"c{i}" for i in range(dim)))


def query_matrix(queries: ArrayLike, space: QuerySpace, field: str = "queries") -> FloatArray:
    """Several queries as a finite matrix. Shape (m, n_dims)."""
    try:
        array = np.array(queries, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"not a numeric array ({exc})") from None
    if array.ndim == 1 and space.n_dims == 1:
        array = array[:, None]
    return bounded_array(field, array, (None, space.n_dims), MAX_ABS_QUERY, "")
