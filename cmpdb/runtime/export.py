"""A CMP from its export JSON (GET /api/v1/cmps/{id}/export), read without the server.

The format is ``server/api/schemas/transfer.py`` (``CmpExport``, schema version 1). Only
what the robot needs is read: the DMP (eq. 2-6), the TP (eq. 8-9, None until learned), the
gains record it was learned with (eq. 7, 11, 13) and the start posture. The pydantic schema
lives in the server extra; here the value types of the core check the numbers instead.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray, finite_array

#: The export format this module reads (``transfer.SCHEMA_VERSION``).
SCHEMA_VERSION = 1


@dataclass(frozen=True, eq=False)
class CmpFile:
    """What the runtime takes from one export. ``gains`` is the stored record (eq. 7 gains
    and ``learning_*`` settings), None for an untrained CMP; ``start_qpos_rad`` Shape (nq,)
    or None."""

    robot: str
    name: str
    dmp: Dmp
    tp: TorquePrimitive | None
    gains: Mapping[str, Any] | None
    start_qpos_rad: FloatArray | None


def read_export(source: Mapping[str, Any] | str | Path) -> CmpFile:
    """An export as a dict, a JSON text, or the path of a JSON file."""
    data = _as_mapping(source)
    version = data.get("schema_version")
    if version != SCHEMA_VERSION:
        raise InvalidInputError(
            "schema_version", f"this runtime reads version {SCHEMA_VERSION}, got {version!r}"
        )
    for key in ("robot", "dmp", "tp"):
        if key not in data:
            raise InvalidInputError(key, "missing")
    if not isinstance(data["dmp"], Mapping):
        raise InvalidInputError("dmp", "must be an object")
    tp_data = data["tp"]
    if tp_data is not None and not isinstance(tp_data, Mapping):
        raise InvalidInputError("tp", "must be an object or null")
    gains = data.get("gains")
    if gains is not None and not isinstance(gains, Mapping):
        raise InvalidInputError("gains", "must be an object or null")
    start = data.get("start_qpos")
    return CmpFile(
        robot=str(data["robot"]),
        name=str(data.get("name", "")),
        dmp=Dmp.from_dict(data["dmp"]),
        tp=None if tp_data is None else TorquePrimitive.from_dict(tp_data),
        gains=None if gains is None else dict(gains),
        start_qpos_rad=None if start is None else finite_array("start_qpos", start, (None,)),
    )


def _as_mapping(source: Mapping[str, Any] | str | Path) -> Mapping[str, Any]:
    if isinstance(source, Mapping):
        return source
    text = source.read_text() if isinstance(source, Path) else str(source)
    if isinstance(source, str) and not text.lstrip().startswith("{"):
        text = Path(source).read_text()  # a path given as a string
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError("export", f"not JSON ({exc})") from None
    if not isinstance(data, Mapping):
        raise InvalidInputError("export", "must be a JSON object")
    return data


def as_float(field: str, value: Any) -> float:
    """A record entry as a float (JSON numbers only: a string or a bool is refused)."""
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating):
        raise InvalidInputError(field, f"must be a number, got {value!r}")
    return float(value)
