"""The compliant movement primitive h(t) = [p_d(t), tau_f(t)] (eq. 1) and its query c."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray, bounded_array

#: Query values beyond this (in their dimension's unit) are refused: the GPR normalises by
#: the examples' mean and std, and sums near 1e308 overflow to Inf.
MAX_ABS_QUERY = 1e6


@dataclass(frozen=True)
class Cmp:
    """A DMP, its TP (None until learned), the query ``c`` Shape (K,) and free metadata."""

    dmp: Dmp
    tp: TorquePrimitive | None
    c: FloatArray
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.dmp, Dmp):
            raise InvalidInputError("dmp", "must be a Dmp")
        if self.tp is not None and not isinstance(self.tp, TorquePrimitive):
            raise InvalidInputError("tp", "must be a TorquePrimitive or None")
        object.__setattr__(self, "c", bounded_array("c", self.c, (None,), MAX_ABS_QUERY, ""))
        object.__setattr__(self, "metadata", dict(self.metadata))

    def to_dict(self) -> dict[str, Any]:
        return {
            "dmp": self.dmp.to_dict(),
            "tp": None if self.tp is None else self.tp.to_dict(),
            "c": self.c.tolist(),
            "metadata": dict(self.metadata),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Cmp:
        for key in ("dmp", "tp", "c"):
            if key not in data:
                raise InvalidInputError(key, "missing")
        tp = None if data["tp"] is None else TorquePrimitive.from_dict(data["tp"])
        return cls(
            dmp=Dmp.from_dict(data["dmp"]),
            tp=tp,
            c=np.asarray(data["c"], dtype=np.float64),
            metadata=data.get("metadata", {}),
        )
