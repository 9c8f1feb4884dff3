"""The gains record stored with a learned CMP, and its check when a CMP is imported."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, fields
from typing import Any

from server.learning.errors import InvalidInputError
from server.learning.protocols.setup import learning_gains
from server.learning.robots import Robot
from server.learning.robots.robot import ImpedanceGains
from server.learning.sim.signal import LearningGains

#: Every key a record may hold: the eq. 7 impedance preset and the eq. 13 learning gains.
GAIN_KEYS = frozenset(
    [f.name for f in fields(ImpedanceGains)] + [f"learning_{f.name}" for f in fields(LearningGains)]
)


def gains_record(robot: Robot, engine: str) -> dict[str, Any]:
    """The impedance preset and eq. 13 gains the TP was learned with (numbers only)."""
    return {
        **asdict(robot.gains["low"]),
        **{f"learning_{k}": v for k, v in asdict(learning_gains(robot, engine)).items()},
    }


def check_gains_record(gains: Mapping[str, float], field: str = "gains") -> None:
    """Raise InvalidInputError naming the key unless every gain is known and >= 0."""
    for key, value in gains.items():
        if key not in GAIN_KEYS:
            raise InvalidInputError(
                f"{field}.{key}", f"unknown gain; known: {', '.join(sorted(GAIN_KEYS))}"
            )
        if not 0.0 <= value < float("inf"):
            raise InvalidInputError(f"{field}.{key}", f"must be finite and >= 0, got {value!r}")
