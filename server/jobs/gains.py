"""The gains record stored with a learned CMP, its check on import, and the compatibility rule.

A record holds the eq. 7 impedance gains the TP was learned under (``kp_n_per_m``, ...),
the learning settings (``learning_alpha_t``, ``learning_beta_t``, ``learning_lambda``,
``learning_p0``, and ``learning_in_contact`` 0 for a TP learned in free space only) and the
``engine``. A TP is a feedforward for one controller: two TPs may be
generalized together only when their impedance gains are equal and both were learned on an
exact engine (eq. 7 with the projected null space). Records of the former rollout engines
(``batched``/``online``, which carry no ``engine`` key) are therefore never mixed in.

``model_sha256``: the hash of the robot's model files the TP was learned on (issue 23). Two
TPs learned on different models (another version of a built-in arm's files, a CMP imported
from a database where the name meant another robot) are never generalized together. A
record without it was learned before models were hashed, when only the built-in arms
existed: it counts as learned on the robot's model of today.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, fields
from typing import Any

from server.learning.errors import InvalidInputError
from server.learning.params import ENGINES, LearningParams
from server.learning.robots.robot import ImpedanceGains

IMPEDANCE_KEYS = tuple(f.name for f in fields(ImpedanceGains))
LEARNING_KEYS = ("learning_alpha_t", "learning_beta_t", "learning_lambda", "learning_p0")
#: 0 when the TP learned in free space only (``learn_in_contact`` false); absent: the paper's.
IN_CONTACT_KEY = "learning_in_contact"
#: 1 when the engine's anti-windup was on; absent: eq. 10 as written (the paper's, and every
#: TP learned before the rule existed).
ANTI_WINDUP_KEY = "learning_anti_windup"
#: 1 when the engine's floor of one execution's eq. 10 gain was on; absent: eq. 10-11 as
#: written (the paper's, and every TP learned before the rule existed).
GAIN_FLOOR_KEY = "learning_gain_floor"
MODEL_KEY = "model_sha256"
#: Every key a record may hold. ``learning_lead_s`` is the former batched engine's.
GAIN_KEYS = frozenset(
    (
        *IMPEDANCE_KEYS,
        *LEARNING_KEYS,
        IN_CONTACT_KEY,
        ANTI_WINDUP_KEY,
        GAIN_FLOOR_KEY,
        "learning_lead_s",
    )
)
_HEX = frozenset("0123456789abcdef")


def gains_record(
    gains: ImpedanceGains, params: LearningParams, model_sha256: str = ""
) -> dict[str, Any]:
    """The impedance gains and learning settings a TP was learned with, and the model."""
    record = {**asdict(gains), **params.to_record()}
    if model_sha256:
        record[MODEL_KEY] = model_sha256
    return record


def check_gains_record(gains: Mapping[str, Any], field: str = "gains") -> None:
    """Raise InvalidInputError naming the key unless every entry is known and valid."""
    for key, value in gains.items():
        if key == "engine":
            if value not in ENGINES:
                raise InvalidInputError(
                    f"{field}.engine", f"must be one of {tuple(ENGINES)}, got {value!r}"
                )
            continue
        if key == MODEL_KEY:
            if not (isinstance(value, str) and len(value) == 64 and set(value) <= _HEX):
                raise InvalidInputError(f"{field}.{key}", "must be 64 lowercase hex digits")
            continue
        if key not in GAIN_KEYS:
            raise InvalidInputError(
                f"{field}.{key}", f"unknown gain; known: {', '.join(sorted(GAIN_KEYS))}"
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidInputError(f"{field}.{key}", f"must be a number, got {value!r}")
        if not 0.0 <= value < float("inf"):
            raise InvalidInputError(f"{field}.{key}", f"must be finite and >= 0, got {value!r}")


def compatible(
    record: Mapping[str, Any] | None, gains: ImpedanceGains, model_sha256: str = ""
) -> bool:
    """Whether a TP learned under ``record`` may be generalized with TPs learned under
    ``gains`` on an exact engine, on the model ``model_sha256`` ("": not checked). A CMP
    with no record (given by a user) is admitted."""
    if record is None:
        return True
    if record.get("engine") not in ENGINES:
        return False
    if not same_model(record, model_sha256):
        return False
    # getattr, not asdict: this runs per example per round, and the fields are plain floats
    return all(record.get(key) == getattr(gains, key) for key in IMPEDANCE_KEYS)


def same_model(record: Mapping[str, Any] | None, model_sha256: str) -> bool:
    """Whether ``record`` was learned on the model ``model_sha256`` (a record without a hash
    predates them: it was learned on a built-in arm, counted as today's model)."""
    learned_on = None if record is None else record.get(MODEL_KEY)
    return not (model_sha256 and learned_on and learned_on != model_sha256)
