"""A user's robot: its model bundle plus the :class:`RobotDefinition` decided at registration.

:func:`define_robot` runs once, where the robot is registered: the conversion (convert.py),
the armature floor and the gains by rule (gain_rule.py), any gains the user gives on top.
Its result is plain data, stored beside the bundle's bytes; :func:`robot_from_definition`
rebuilds the :class:`Robot` from the two in any process, deciding nothing again (a change
of the rule never changes a stored robot under its CMPs).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import mujoco
import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.robots.bundle import ModelBundle
from server.learning.robots.convert import (
    BASE_SITE,
    TIMESTEP_S,
    Conversion,
    ConversionError,
    ConversionOptions,
    apply_conversion,
    plan_conversion,
)
from server.learning.robots.gain_rule import LEARNING_RATE, armature_floor, gains_by_rule
from server.learning.robots.robot import ImpedanceGains, Robot

PRESETS = ("low", "stiff")
SOURCES = ("built-in", "mjcf", "menagerie")
_GAIN_KEYS = tuple(f.name for f in fields(ImpedanceGains))


@dataclass(frozen=True)
class RobotDefinition:
    """What rebuilds a registered robot from its bundle: ``conversion``, the ``gains``
    presets, eq. 13's ``learning_rate`` r per learning preset, where it came from
    (``source``, ``origin``) and what the rule derived (``rule``, for GET /robots)."""

    conversion: Conversion
    gains: Mapping[str, ImpedanceGains]
    learning_rate: Mapping[str, float]
    source: str
    #: The MJCF's path in the bundle (``ModelBundle.root``).
    root: str
    origin: str = ""
    rule: Mapping[str, Any] = field(default_factory=dict)
    #: The gains (dotted names) a user set, over the rule's.
    overridden: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "conversion": self.conversion.to_dict(),
            "gains": {name: asdict(g) for name, g in self.gains.items()},
            "learning_rate": dict(self.learning_rate),
            "source": self.source,
            "root": self.root,
            "origin": self.origin,
            "rule": dict(self.rule),
            "overridden": list(self.overridden),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RobotDefinition:
        return cls(
            conversion=Conversion.from_dict(dict(data["conversion"])),
            gains={name: ImpedanceGains(**g) for name, g in data["gains"].items()},
            learning_rate={k: float(v) for k, v in data["learning_rate"].items()},
            source=str(data["source"]),
            root=str(data["root"]),
            origin=str(data.get("origin", "")),
            rule=dict(data.get("rule", {})),
            overridden=tuple(data.get("overridden", ())),
        )


def define_robot(
    bundle: ModelBundle,
    options: ConversionOptions,
    *,
    source: str,
    origin: str = "",
    overrides: Mapping[str, Any] | None = None,
) -> RobotDefinition:
    """Convert, floor the armature, derive the gains; raises ConversionError (or
    InvalidInputError for bad ``overrides``) with the reason."""
    if source not in SOURCES:
        raise InvalidInputError("source", f"must be one of {SOURCES}, got {source!r}")
    conversion = plan_conversion(bundle.spec(), options)
    model = apply_conversion(bundle.spec(), conversion).compile()
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, conversion.ee_site)
    home = np.asarray(conversion.home_qpos)
    limits = np.asarray(conversion.torque_limit_nm)
    bare = np.asarray(model.dof_armature) == 0.0
    floor = armature_floor(model, home, site, limits, bare)
    notes = list(conversion.notes)
    if floor > 0.0:
        names = [n for n, b in zip(conversion.joint_names, bare, strict=True) if b]
        notes.append(f"armature {floor:.3g} kg m^2 added on {names} (the rule's floor)")
    conversion = replace(
        conversion,
        armature_kg_m2=tuple(float(a) for a in model.dof_armature),
        notes=tuple(notes),
    )
    rule = gains_by_rule(model, home, site, limits, TIMESTEP_S)
    gains, rates, overridden = _with_overrides(rule.presets, rule.learning_rate, overrides or {})
    return RobotDefinition(
        conversion=conversion,
        gains=gains,
        learning_rate=rates,
        source=source,
        root=bundle.root,
        origin=origin,
        rule={**rule.to_dict(), "armature_floor_kg_m2": floor},
        overridden=overridden,
    )


def _with_overrides(
    presets: Mapping[str, ImpedanceGains],
    rates: Mapping[str, float],
    overrides: Mapping[str, Any],
) -> tuple[dict[str, ImpedanceGains], dict[str, float], tuple[str, ...]]:
    """``overrides``: {"low": {"kp_n_per_m": ...}, "stiff": {...}, "learning_rate":
    {"default": r}}, each entry optional."""
    known = (*PRESETS, "learning_rate")
    for key in overrides:
        if key not in known:
            raise InvalidInputError(f"gains.{key}", f"unknown; known: {', '.join(known)}")
    gains, changed = dict(presets), []
    for preset in PRESETS:
        given = overrides.get(preset) or {}
        if not isinstance(given, Mapping):
            raise InvalidInputError(f"gains.{preset}", "must be an object of gains")
        for key in given:
            if key not in _GAIN_KEYS:
                raise InvalidInputError(
                    f"gains.{preset}.{key}", f"unknown gain; known: {', '.join(_GAIN_KEYS)}"
                )
            changed.append(f"{preset}.{key}")
        gains[preset] = replace(gains[preset], **{k: float(v) for k, v in given.items()})
    new_rates = dict(rates)
    for key, value in (overrides.get("learning_rate") or {}).items():
        if key not in LEARNING_RATE:
            raise InvalidInputError(
                f"gains.learning_rate.{key}", f"unknown preset; known: {', '.join(LEARNING_RATE)}"
            )
        if not (isinstance(value, int | float) and 0.0 < float(value) < float("inf")):
            raise InvalidInputError(f"gains.learning_rate.{key}", f"must be > 0, got {value!r}")
        new_rates[key] = float(value)
        changed.append(f"learning_rate.{key}")
    return gains, new_rates, tuple(changed)


def robot_from_definition(name: str, bundle: ModelBundle, definition: RobotDefinition) -> Robot:
    """The registered robot ``name``: ``bundle``'s model with ``definition``'s edits."""
    conversion = definition.conversion

    def spec() -> mujoco.MjSpec:
        return apply_conversion(bundle.spec(), conversion)

    if conversion.dof < 1:
        raise ConversionError("model", f"{name}: the definition has no joints")
    where = f" ({definition.origin})" if definition.origin else ""
    return Robot(
        name=name,
        dof=conversion.dof,
        joint_names=conversion.joint_names,
        ee_site=conversion.ee_site,
        base_body=conversion.base_body,
        base_site=BASE_SITE,
        home_qpos=np.asarray(conversion.home_qpos, dtype=np.float64),
        torque_limit_nm=np.asarray(conversion.torque_limit_nm, dtype=np.float64),
        timestep_s=TIMESTEP_S,
        gains=dict(definition.gains),
        spec_factory=spec,
        description=f"{definition.source} robot{where}, {conversion.dof} torque motors",
        source=definition.source,
        bundle_factory=lambda: bundle,
        learning_rate=dict(definition.learning_rate),
        conversion_notes=conversion.notes,
    )
