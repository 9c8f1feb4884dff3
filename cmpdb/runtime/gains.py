"""The gains the runtime runs with: eq. 7's impedance, eq. 13's learning signal, eq. 11's RLS.

They come from a learned CMP's gains record (``server/jobs/gains.py`` writes it: the
impedance gains by name, then ``learning_alpha_t``, ``learning_beta_t``, ``learning_lambda``,
``learning_p0`` and ``learning_anti_windup`` 1 when the engine's rule was on), or are given.
The names and units are ``ImpedanceGains``' and ``LearningParams``' (server/learning), kept
apart from them because those modules load MuJoCo with the robot registry.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from cmpdb.runtime.export import as_float
from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.rls import LAMBDA, check_p0
from server.learning.validation import finite, positive

#: Record keys of the impedance gains (eq. 7) -> whether the record must hold them.
_IMPEDANCE = {
    "kp_n_per_m": True,
    "kd_ns_per_m": True,
    "kn_nms_per_rad": True,
    "ki": False,
    "kq_nm_per_rad": False,
}


@dataclass(frozen=True)
class RuntimeGains:
    """Eq. 7: K_p ``kp_n_per_m`` [N/m], K_d ``kd_ns_per_m`` [N s/m], K_n ``kn_nms_per_rad``
    [N m s/rad] (the damping -N K_n q_dot), K_i ``ki`` [N s^2/m], the posture spring
    ``kq_nm_per_rad`` [N m/rad]. Eq. 13: ``alpha_t`` [N/m], ``beta_t`` [N s/m]. Eq. 11:
    forgetting factor ``lam`` and initial covariance ``p0``. ``anti_windup``: the engine's
    rule at saturated motors (docs/decisions/anti-windup.md); False is eq. 10 as written.
    ``gain_floor`` (opt-in): the engine's floor of one execution's eq. 10 gain per basis at
    K_p / alpha_t (docs/decisions/execution-gain-floor.md); False (the default) is eq. 10-11
    as written."""

    kp_n_per_m: float
    kd_ns_per_m: float
    kn_nms_per_rad: float
    alpha_t: float
    beta_t: float
    ki: float = 0.0
    kq_nm_per_rad: float = 0.0
    lam: float = LAMBDA
    p0: float = 1.0
    anti_windup: bool = True
    gain_floor: bool = False

    def __post_init__(self) -> None:
        positive("gains.kp_n_per_m", self.kp_n_per_m)
        for name in ("kd_ns_per_m", "kn_nms_per_rad", "ki", "kq_nm_per_rad"):
            if finite(f"gains.{name}", getattr(self, name)) < 0.0:
                raise InvalidInputError(f"gains.{name}", "must be >= 0")
        LearningGains(self.alpha_t, self.beta_t)  # finite and >= 0, named
        lam = finite("gains.lam", self.lam)
        if not 0.0 < lam <= 1.0:
            raise InvalidInputError("gains.lam", f"forgetting factor must lie in (0, 1], got {lam}")
        check_p0("gains.p0", self.p0)

    @classmethod
    def from_record(cls, record: Mapping[str, Any], **overrides: Any) -> RuntimeGains:
        """From an export's ``gains``; ``overrides`` replace fields by name. A record without
        ``learning_anti_windup`` learned with eq. 10 as written (anti_windup False), one without
        ``learning_gain_floor`` with eq. 10-11 as written (gain_floor False)."""
        values: dict[str, Any] = {}
        for key, required in _IMPEDANCE.items():
            if key in record:
                values[key] = as_float(f"gains.{key}", record[key])
            elif required and key not in overrides:
                raise InvalidInputError(f"gains.{key}", "missing")
        for key, name in (
            ("learning_alpha_t", "alpha_t"),
            ("learning_beta_t", "beta_t"),
            ("learning_lambda", "lam"),
            ("learning_p0", "p0"),
        ):
            if key in record:
                values[name] = as_float(f"gains.{key}", record[key])
            elif name in ("alpha_t", "beta_t") and name not in overrides:
                raise InvalidInputError(f"gains.{key}", "missing")
        values["anti_windup"] = record.get("learning_anti_windup", 0) == 1
        values["gain_floor"] = record.get("learning_gain_floor", 0) == 1
        values.update(overrides)
        return cls(**values)

    @property
    def min_execution_gain(self) -> float:
        """The floor of one execution's eq. 10 gain per basis: K_p / alpha_t (0: none)."""
        if not self.gain_floor or self.alpha_t <= 0.0:
            return 0.0
        return self.kp_n_per_m / self.alpha_t

    def with_(self, **changes: Any) -> RuntimeGains:
        return replace(self, **changes)

    @property
    def has_nullspace_term(self) -> bool:
        return self.kn_nms_per_rad != 0.0 or self.kq_nm_per_rad != 0.0
