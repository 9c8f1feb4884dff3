"""Impedance gains and eq. 13's learning rate by rule, from the arm's own dynamics.

One rule for every registered arm (docs/decisions/gains-by-rule.md gives it with its
numbers on five arms). Inputs, all at the home posture q_0: the operational-space inertia
of the end effector Lambda = (J M^-1 J^T)^-1 (J: the site's translational Jacobian, Shape
(3, nv); M: the joint-space inertia, armature included), the joint inertia diag(M), the
gravity torque g(q_0), the motor limits tau_max and the control period dt = 1 ms.

- ``low`` K_p = omega^2 lambda_max(Lambda), omega = 2 pi F_LOW_HZ: the heaviest Cartesian
  direction oscillates at F_LOW_HZ, the lighter ones faster. Low enough that a zero TP
  misses a 1 s reach by millimetres to centimetres (the paper's compliant regime), high
  enough to track it. By this measure the measured presets sit at 2.1 Hz (coman_arm) and
  2.9 Hz (iiwa14); F_LOW_HZ lies in that span (2.5 Hz left the Kinova Gen3's reaches at 4
  executions, its second one 1.61 mm for the check's 1.5; 2.75 Hz gives 3).
- K_d = 2 zeta sqrt(K_p lambda_max), zeta = 1: critical along the heaviest direction,
  overdamped along the others (never oscillating).
- ``stiff``: STIFF_FACTOR x K_p (the measured presets' 15x, "about 10x"), K_d critical again.
- K_n = omega median(diag M) [N m s/rad]: the self-motion of a typical joint is damped at the
  task's rate 1/omega.
- K_q = |N g(q_0)|_inf / SAG_RAD: the null-space spring holds gravity's pull on the
  self-motion to SAG_RAD (a 7-DOF arm's 4 self-motion DOF fall into a joint limit within
  2 s without it; test_robots.py measures it on iiwa14). 0 for a 3-DOF arm (N = 0).
- Motor limits: K_p is capped so that the feedback force of an error of CAP_ERROR_M (5 cm
  low, 5 mm stiff: what each preset is meant to leave) stays within the force F_cap the
  motors exert in every direction at home beyond holding gravity: F_cap = min_u min_j
  (tau_max_j - |g_j|) / |(J^T u)_j| over unit directions u.
- Explicit-loop stability: eq. 7 applies its damping D = K_d J^T J + K_n N as a torque
  computed from the state at the start of each 1 ms step, and an explicit damper is stable
  only while dt lambda_max(M^-1 D) < 2. Each preset must stay within STABILITY_MARGIN
  (0.5 low, 1.0 stiff); ``armature_floor`` gives joints without armature the least that
  achieves it, and a K_d still beyond it is lowered to it.
- eq. 13: alpha_t = r K_p(low) with r dimensionless: the fraction of the feedback force at
  the current error that one execution adds to the TP. LEARNING_RATE holds r per preset:
  coman_arm's measured 0.6 (iiwa14's 0.7; 0.5-1.0 all converge there) for ``default``, and
  0.4, between their 0.3 and 0.5, for ``paper``; beta_t = 0.5 s alpha_t (the paper's ratio).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import mujoco
import numpy as np

from server.learning.impedance import nullspace_projector
from server.learning.robots.robot import ImpedanceGains
from server.learning.validation import FloatArray

F_LOW_HZ = 2.75
ZETA = 1.0
STIFF_FACTOR = 15.0
SAG_RAD = 0.05
#: The largest error each preset is meant to leave [m]: its feedback force must not
#: saturate a motor there.
CAP_ERROR_M = {"low": 0.05, "stiff": 0.005}
#: Stability index each preset must stay within (explicit damper: stable below 2).
STABILITY_MARGIN = {"low": 0.5, "stiff": 1.0}
LEARNING_RATE = {"default": 0.6, "paper": 0.4}
#: The armature search [kg m^2]: geometric bisection between these.
ARMATURE_RANGE_KG_M2 = (1e-4, 1.0)
_DIRECTIONS = 200


@dataclass(frozen=True)
class HomeDynamics:
    """The rule's inputs at q_0: ``lambda_kg`` eigenvalues of Lambda Shape (3,) [kg],
    ``joint_inertia_kg_m2`` diag(M) Shape (nv,), ``gravity_nm`` g(q_0) Shape (nv,),
    ``nullspace_gravity_nm`` |N g|_inf, ``force_capacity_n`` F_cap [N]."""

    lambda_kg: tuple[float, float, float]
    joint_inertia_kg_m2: tuple[float, ...]
    gravity_nm: tuple[float, ...]
    nullspace_gravity_nm: float
    force_capacity_n: float


@dataclass(frozen=True)
class RuleGains:
    """``low`` and ``stiff`` presets, eq. 13's rate r per learning preset, and the inputs."""

    low: ImpedanceGains
    stiff: ImpedanceGains
    learning_rate: dict[str, float]
    dynamics: HomeDynamics
    #: dt lambda_max(M^-1 D) of each preset (< 2 stable; the rule keeps low <= 0.5).
    stability: dict[str, float]
    capped: tuple[str, ...] = ()

    @property
    def presets(self) -> dict[str, ImpedanceGains]:
        return {"low": self.low, "stiff": self.stiff}

    def to_dict(self) -> dict[str, Any]:
        return {
            "low": asdict(self.low),
            "stiff": asdict(self.stiff),
            "learning_rate": dict(self.learning_rate),
            "dynamics": asdict(self.dynamics),
            "stability": dict(self.stability),
            "capped": list(self.capped),
        }


def _state(
    model: mujoco.MjModel, qpos: FloatArray, site_id: int
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(J Shape (3, nv) [m/rad], M Shape (nv, nv) [kg m^2], g Shape (nv,) [N m]) at ``qpos``."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, site_id)
    inertia = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, inertia)
    return jac, inertia, np.array(data.qfrc_bias)


def operational_inertia_kg(jac: FloatArray, inertia: FloatArray) -> FloatArray:
    """Lambda = (J M^-1 J^T)^-1 Shape (3, 3) [kg]."""
    return np.asarray(np.linalg.inv(jac @ np.linalg.solve(inertia, jac.T)))


def _force_capacity_n(jac: FloatArray, gravity: FloatArray, limit: FloatArray) -> float:
    """min over directions u of the force along u the motors give beyond gravity [N]."""
    k = np.arange(_DIRECTIONS) + 0.5  # a Fibonacci sphere of unit directions
    polar = np.arccos(1.0 - 2.0 * k / _DIRECTIONS)
    azimuth = np.pi * (1.0 + 5.0**0.5) * k
    u = np.stack(
        [np.cos(azimuth) * np.sin(polar), np.sin(azimuth) * np.sin(polar), np.cos(polar)], 1
    )
    spare = np.maximum(limit - np.abs(gravity), 0.0)  # Shape (nv,)
    per_unit = np.abs(u @ jac)  # |(J^T u)_j| Shape (n, nv)
    with np.errstate(divide="ignore"):
        force = np.where(per_unit > 1e-12, spare / per_unit, np.inf).min(axis=1)
    return float(force.min())


def stability_index(
    jac: FloatArray, inertia: FloatArray, gains: ImpedanceGains, timestep_s: float
) -> float:
    """dt lambda_max(M^-1 D), D = K_d J^T J + K_n N: below 2 the explicit damping is stable."""
    damping = gains.kd_ns_per_m * jac.T @ jac + gains.kn_nms_per_rad * nullspace_projector(jac)
    eig = np.linalg.eigvals(np.linalg.solve(inertia, damping))
    return float(timestep_s * np.max(eig.real))


def home_dynamics(
    model: mujoco.MjModel, qpos: FloatArray, site_id: int, limit_nm: FloatArray
) -> HomeDynamics:
    jac, inertia, gravity = _state(model, qpos, site_id)
    eig = np.linalg.eigvalsh(operational_inertia_kg(jac, inertia))
    return HomeDynamics(
        lambda_kg=(float(eig[0]), float(eig[1]), float(eig[2])),
        joint_inertia_kg_m2=tuple(float(v) for v in np.diag(inertia)),
        gravity_nm=tuple(float(v) for v in gravity),
        nullspace_gravity_nm=float(np.abs(nullspace_projector(jac) @ gravity).max()),
        force_capacity_n=_force_capacity_n(jac, gravity, np.asarray(limit_nm, dtype=float)),
    )


def gains_by_rule(
    model: mujoco.MjModel,
    qpos: FloatArray,
    site_id: int,
    limit_nm: FloatArray,
    timestep_s: float,
) -> RuleGains:
    """The presets and learning rate of the module's rule for ``model`` at ``qpos``."""
    dyn = home_dynamics(model, qpos, site_id, limit_nm)
    heaviest = dyn.lambda_kg[2]
    omega = 2.0 * np.pi * F_LOW_HZ
    capped = []
    kp = {"low": omega**2 * heaviest, "stiff": STIFF_FACTOR * omega**2 * heaviest}
    for name, error_m in CAP_ERROR_M.items():
        if kp[name] * error_m > dyn.force_capacity_n:
            kp[name] = dyn.force_capacity_n / error_m
            capped.append(f"{name}.kp_n_per_m (motor limits)")
    shared = {
        "kn_nms_per_rad": float(omega * np.median(dyn.joint_inertia_kg_m2)),
        "kq_nm_per_rad": float(dyn.nullspace_gravity_nm / SAG_RAD),
    }

    def preset(kp: float) -> ImpedanceGains:
        return ImpedanceGains(kp, 2.0 * ZETA * float(np.sqrt(kp * heaviest)), **shared)

    jac, inertia, _ = _state(model, qpos, site_id)
    presets, index = {}, {}
    for name, margin in STABILITY_MARGIN.items():
        gains = preset(kp[name])
        index[name] = stability_index(jac, inertia, gains, timestep_s)
        if index[name] > margin:
            gains = _damping_capped(jac, inertia, gains, timestep_s, margin)
            index[name] = stability_index(jac, inertia, gains, timestep_s)
            capped.append(f"{name}.kd_ns_per_m (explicit-loop stability)")
        presets[name] = gains
    return RuleGains(
        presets["low"], presets["stiff"], dict(LEARNING_RATE), dyn, index, tuple(capped)
    )


def _damping_capped(
    jac: FloatArray, inertia: FloatArray, gains: ImpedanceGains, timestep_s: float, margin: float
) -> ImpedanceGains:
    """``gains`` with the largest K_d (bisection) whose stability index is ``margin``."""
    lo, hi = 0.0, gains.kd_ns_per_m
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        trial = replace(gains, kd_ns_per_m=mid)
        if stability_index(jac, inertia, trial, timestep_s) <= margin:
            lo = mid
        else:
            hi = mid
    return replace(gains, kd_ns_per_m=lo)


def armature_floor(
    model: mujoco.MjModel,
    qpos: FloatArray,
    site_id: int,
    limit_nm: FloatArray,
    joints: FloatArray,
) -> float:
    """The smallest armature [kg m^2] on the dofs ``joints`` (bool Shape (nv,): those with
    none) with which both presets of the rule, uncapped, are within STABILITY_MARGIN (0
    when they are without any). Edits ``model.dof_armature`` and leaves the floor in it."""
    dt = float(model.opt.timestep)

    def stable(armature: float) -> bool:
        model.dof_armature[joints] = armature
        rule = gains_by_rule(model, qpos, site_id, limit_nm, dt)
        return not any("stability" in what for what in rule.capped)

    if not np.any(joints) or stable(0.0):
        model.dof_armature[joints] = 0.0
        return 0.0
    lo, hi = np.log(ARMATURE_RANGE_KG_M2[0]), np.log(ARMATURE_RANGE_KG_M2[1])
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if stable(float(np.exp(mid))):
            hi = mid
        else:
            lo = mid
    floor = float(np.exp(hi))
    model.dof_armature[joints] = floor
    return floor
