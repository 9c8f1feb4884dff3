"""CMP writes: create, update with optimistic concurrency, store a learned TP, delete.

Every value is validated before it is written: DMP and TP go through the learning core's
value types (which refuse non-finite arrays and wrong shapes), scalars through ``finite``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any

from numpy.typing import ArrayLike
from sqlalchemy.orm import Session
from sqlalchemy.orm.exc import StaleDataError

from db.engine import json_serializer
from db.errors import StaleVersionError
from db.models import CmpRecord, CmpStatus, Provenance
from db.repository.cmp_queries import get_cmp, query_space_dim
from db.repository.robots import get_robot
from server.learning.cmp import Cmp
from server.learning.demonstration import FitReport
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.space import (
    QUERY_SPACE_NAME_PATTERN,
    check_known_dimension,
    payload_kg,
    space_for,
)
from server.learning.tp import TorquePrimitive
from server.learning.validation import finite, finite_array

#: A CMP's DMP moves the end effector in Cartesian space: x, y, z [m].
CARTESIAN_DIM = 3
QUERY_SPACE_PATTERN = re.compile(QUERY_SPACE_NAME_PATTERN)
NAME_MAX_CHARS = 200
#: Largest accepted metadata object, serialized [bytes].
METADATA_MAX_BYTES = 64 * 1024
#: Nesting of arrays and objects in metadata: pydantic's serializer gives up at 255 and
#: JSON parsers (the client's, Python's) at about 200, so a deeper object would be stored
#: and then be unreadable.
METADATA_MAX_DEPTH = 32


def create_cmp(
    session: Session,
    *,
    robot: str,
    name: str,
    cmp: Cmp,
    query_space: str,
    provenance: Provenance,
    status: CmpStatus = CmpStatus.UNTRAINED,
    gains: Mapping[str, Any] | None = None,
    e_p: float | None = None,
    mean_error_m: float | None = None,
    source_job_id: int | None = None,
    fit: FitReport | None = None,
    start_qpos: ArrayLike | None = None,
) -> CmpRecord:
    """Insert a CMP of ``robot`` (whose row must exist) and return it with its id; ``fit``:
    how its DMP fits the demonstrations it was fitted to, when it was.

    ``start_qpos`` Shape (dof,) [rad]: the posture its executions start from (None: computed
    from the DMP's y0 when a job runs). Raises InvalidInputError when the query's dimension
    differs from that of the robot's CMPs in the same ``query_space``, or the DMP/TP/start
    posture do not fit the robot.
    """
    robot_record = get_robot(session, name=robot, for_update=True)  # serializes the check
    _check_name(name)
    if not QUERY_SPACE_PATTERN.match(query_space):
        raise InvalidInputError("query_space", f"must match {QUERY_SPACE_PATTERN.pattern}")
    if cmp.dmp.n_dof != CARTESIAN_DIM:
        raise InvalidInputError("dmp.w", f"needs {CARTESIAN_DIM} rows (x, y, z)")
    if cmp.tp is not None and cmp.tp.n_joints != robot_record.dof:
        raise InvalidInputError("tp.w", f"needs {robot_record.dof} rows, one per joint")
    posture = None
    if start_qpos is not None:
        posture = finite_array("start_qpos", start_qpos, (robot_record.dof,)).tolist()
    if status == CmpStatus.LEARNED and cmp.tp is None:
        raise InvalidInputError("tp", "a learned CMP needs a torque primitive")
    check_known_dimension(query_space, int(cmp.c.size))
    payload_kg(space_for(query_space, int(cmp.c.size)), cmp.c, cmp.metadata)  # jobs run it
    known_dim = query_space_dim(session, robot=robot, query_space=query_space)
    if known_dim is not None and known_dim != cmp.c.size:
        raise InvalidInputError(
            "query",
            f"query space {query_space!r} of robot {robot!r} has dimension {known_dim}, "
            f"got {cmp.c.size}",
        )
    record = CmpRecord(
        robot=robot,
        name=name,
        query_space=query_space,
        query_dim=int(cmp.c.size),
        query=cmp.c.tolist(),
        dmp=cmp.dmp.to_dict(),
        fit=None if fit is None else fit.to_dict(),
        tp=None if cmp.tp is None else cmp.tp.to_dict(),
        gains=_json_object("gains", gains) if gains is not None else None,
        e_p=_optional_error("e_p", e_p),
        mean_error_m=_optional_error("mean_error_m", mean_error_m),
        status=CmpStatus(status).value,
        provenance=Provenance(provenance).value,
        source_job_id=source_job_id,
        meta=_json_object("metadata", cmp.metadata),
        start_qpos=posture,
    )
    session.add(record)
    session.flush()
    return record


def update_cmp(
    session: Session,
    *,
    cmp_id: int,
    expected_version: int,
    name: str | None = None,
    metadata: Mapping[str, Any] | None = None,
) -> CmpRecord:
    """Change name and/or metadata if the row is still at ``expected_version``."""
    record = _at_version(session, cmp_id=cmp_id, expected_version=expected_version)
    if name is not None:
        _check_name(name)
        record.name = name
    if metadata is not None:
        record.meta = _json_object("metadata", metadata)
        payload_kg(space_for(record.query_space, record.query_dim), record.query, record.meta)
    _flush_versioned(session, record, expected_version)
    return record


def set_learned_state(
    session: Session,
    *,
    cmp_id: int,
    expected_version: int,
    tp: TorquePrimitive,
    gains: Mapping[str, Any],
    e_p: float,
    mean_error_m: float,
    status: CmpStatus,
    provenance: Provenance | None = None,
    source_job_id: int | None = None,
) -> CmpRecord:
    """Store a (re)learned TP with its verification errors (for the job runners)."""
    record = _at_version(session, cmp_id=cmp_id, expected_version=expected_version)
    robot_dof = get_robot(session, name=record.robot).dof
    if tp.n_joints != robot_dof:
        raise InvalidInputError("tp.w", f"needs {robot_dof} rows, one per joint")
    record.tp = tp.to_dict()
    record.gains = _json_object("gains", gains)
    record.e_p = _optional_error("e_p", e_p)
    record.mean_error_m = _optional_error("mean_error_m", mean_error_m)
    record.status = CmpStatus(status).value
    if provenance is not None:
        record.provenance = Provenance(provenance).value
    if source_job_id is not None:
        record.source_job_id = source_job_id
    _flush_versioned(session, record, expected_version)
    return record


def delete_cmp(session: Session, *, cmp_id: int, expected_version: int | None = None) -> None:
    if expected_version is None:
        record = get_cmp(session, cmp_id=cmp_id)
    else:
        record = _at_version(session, cmp_id=cmp_id, expected_version=expected_version)
    session.delete(record)
    session.flush()


def cmp_value(record: CmpRecord, *, metadata: Mapping[str, Any] | None = None) -> Cmp:
    """The row as the learning core's validated value type (``metadata`` in place of the
    row's own, when given)."""
    return Cmp(
        dmp=Dmp.from_dict(record.dmp),
        tp=None if record.tp is None else TorquePrimitive.from_dict(record.tp),
        c=record.query,  # type: ignore[arg-type]  # Cmp converts the list to an array
        metadata=record.meta if metadata is None else metadata,
    )


def _at_version(session: Session, *, cmp_id: int, expected_version: int) -> CmpRecord:
    record = get_cmp(session, cmp_id=cmp_id)
    if record.version != expected_version:
        raise StaleVersionError("cmp", cmp_id, expected=expected_version, actual=record.version)
    return record


def _flush_versioned(session: Session, record: CmpRecord, expected_version: int) -> None:
    """Flush; the mapper's UPDATE ... WHERE version = expected matches no row if another
    transaction committed a change after we read the row."""
    cmp_id = record.id  # read first: a failed flush expires the record's attributes
    try:
        session.flush()
    except StaleDataError:
        raise StaleVersionError("cmp", cmp_id, expected=expected_version, actual=None) from None


def _check_name(name: str) -> None:
    if not name.strip() or len(name) > NAME_MAX_CHARS:
        raise InvalidInputError("name", f"must be 1 to {NAME_MAX_CHARS} characters, not blank")
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in name):  # PostgreSQL refuses NUL in text
        raise InvalidInputError("name", "must not hold control characters (NUL, newline, ...)")


def _optional_error(field: str, value: float | None) -> float | None:
    if value is None:
        return None
    number = finite(field, value)
    if number < 0.0:
        raise InvalidInputError(field, f"must be >= 0, got {value!r}")
    return number


def _json_object(field: str, value: Mapping[str, Any]) -> dict[str, Any]:
    """A JSON object without NaN/Inf, at most METADATA_MAX_BYTES when serialized and
    METADATA_MAX_DEPTH levels deep."""
    if not isinstance(value, Mapping):
        raise InvalidInputError(field, "must be a JSON object")
    if _depth(dict(value)) > METADATA_MAX_DEPTH:  # first: serializing it could recurse
        raise InvalidInputError(field, f"nested deeper than {METADATA_MAX_DEPTH} levels")
    try:
        text = json_serializer(dict(value))
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"not plain JSON without NaN/Inf ({exc})") from None
    if len(text.encode()) > METADATA_MAX_BYTES:
        raise InvalidInputError(field, f"larger than {METADATA_MAX_BYTES} bytes")
    if "\\u0000" in text and _holds_nul(dict(value)):  # PostgreSQL's JSON cannot hold NUL
        raise InvalidInputError(field, "must not hold a NUL character (\\u0000)")
    result: dict[str, Any] = json.loads(text)
    return result


def _holds_nul(value: Any) -> bool:
    """Whether a string in the parsed JSON ``value`` (keys too) holds a NUL."""
    stack = [value]
    while stack:
        node = stack.pop()
        if isinstance(node, str) and "\x00" in node:
            return True
        if isinstance(node, dict):
            stack.extend(node.keys())
            stack.extend(node.values())
        elif isinstance(node, list):
            stack.extend(node)
    return False


def _depth(value: Any) -> int:
    """Levels of arrays and objects in a parsed JSON value (a scalar: 0); iterative, so
    any depth is measured without recursion."""
    deepest, stack = 0, [(value, 1)]
    while stack:
        node, level = stack.pop()
        if isinstance(node, dict):
            node = list(node.values())
        if isinstance(node, list):
            deepest = max(deepest, level)
            stack.extend((child, level + 1) for child in node)
    return deepest
