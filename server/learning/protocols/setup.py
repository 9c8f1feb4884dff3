"""Shared set-up of the protocols: demonstrations, plans, engines, per-robot learning gains."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from server.learning.controller import LearningGains
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.params import PAPER_BETA_OVER_ALPHA_S, PAPER_P0, PRESETS, LearningParams
from server.learning.rls import DEFAULT_LAMBDA, LAMBDA
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.engine import ExactEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.validation import FloatArray

#: Engine names a job may ask for: ``exact`` (mujoco.batch) and ``reference`` (plain
#: MuJoCo per simulation). Both run the same eq. 7 and eq. 10-13 every control step.
ENGINES = {"exact": "batch", "reference": "reference"}
DEFAULT_ENGINE = "exact"
REACH_RADIUS_M = 0.14
REACH_DURATION_S = 1.0
DEMO_RATE_HZ = 1000.0


#: alpha_t / K_p per robot and preset, chosen on the learning matrix (protocols/matrix.py:
#: 20 movements of 0.3-5 s, 2-25 cm, 3-D, arcs, 100 Hz-1 kHz and jittered demonstrations,
#: payloads 0-1.5 kg), never on one protocol; beta_t / alpha_t = 0.5 s throughout.
#: ``default`` (lambda = 0.999): coman_arm 0.6 converges on all 20 (0.5 leaves the slowest
#: at 11 executions, 0.7 misses one); iiwa14 0.7 (0.5-1.0 all converge, 1.4 does not).
#: ``paper`` (lambda = 0.995): coman_arm 0.3 (0.35-0.5 leave the 1 kg / 2 s movement on a
#: plateau just above e_c), iiwa14 0.5 (0.4-0.6 converge on all 20).
LEARNING_RATE = {
    "default": {"coman_arm": 0.6, "iiwa14": 0.7},
    "paper": {"coman_arm": 0.3, "iiwa14": 0.5},
}
DEFAULT_LEARNING_RATE = 0.5
LAMBDA_BY_PRESET = {"default": DEFAULT_LAMBDA, "paper": LAMBDA}


def learning_params(
    robot: Robot,
    *,
    preset: str = "default",
    engine: str | None = None,
    alpha_t: float | None = None,
    beta_t: float | None = None,
    lam: float | None = None,
    p0: float | None = None,
    learn_in_contact: bool | None = None,
) -> LearningParams:
    """The robot's learning settings from ``preset``, with any value given overriding it.

    alpha_t = r K_p of the low preset (r from LEARNING_RATE), beta_t = 0.5 s x alpha_t,
    P_0 = 1; lambda 0.999 (``default``) or the paper's 0.995 (``paper``). ``beta_t``
    follows an overridden alpha_t.
    """
    if preset not in PRESETS:
        raise InvalidInputError("preset", f"must be one of {PRESETS}, got {preset!r}")
    engine = engine or DEFAULT_ENGINE
    if engine not in ENGINES:
        raise InvalidInputError("engine", f"must be one of {tuple(ENGINES)}, got {engine!r}")
    rate = LEARNING_RATE[preset].get(robot.arm or robot.name, DEFAULT_LEARNING_RATE)
    alpha = rate * robot.gains["low"].kp_n_per_m if alpha_t is None else alpha_t
    return LearningParams(
        engine=engine,
        alpha_t=alpha,
        beta_t=PAPER_BETA_OVER_ALPHA_S * alpha if beta_t is None else beta_t,
        lam=LAMBDA_BY_PRESET[preset] if lam is None else lam,
        p0=PAPER_P0 if p0 is None else p0,
        learn_in_contact=True if learn_in_contact is None else learn_in_contact,
    )


def learning_gains(robot: Robot) -> LearningGains:
    """The robot's default eq. 13 gains (``learning_params(robot).gains``)."""
    return learning_params(robot).gains


def min_jerk(times_s: ArrayLike, duration_s: float, p0_m: ArrayLike, p1_m: ArrayLike) -> FloatArray:
    """Minimum-jerk point-to-point positions at ``times_s`` [s]. Shape (n, D) [m]."""
    u = np.clip(np.asarray(times_s, dtype=float) / duration_s, 0.0, 1.0)[:, None]
    p0, p1 = np.asarray(p0_m, dtype=float), np.asarray(p1_m, dtype=float)
    return np.asarray(p0 + (p1 - p0) * (10 * u**3 - 15 * u**4 + 6 * u**5))


def min_jerk_demo(
    p0_m: ArrayLike, p1_m: ArrayLike, duration_s: float, rate_hz: float = DEMO_RATE_HZ
) -> tuple[FloatArray, FloatArray]:
    """A synthetic demonstration: (times [s] Shape (n,), positions [m] Shape (n, 3))."""
    times = np.arange(0.0, duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    return times, min_jerk(times, duration_s, p0_m, p1_m)


def reach_offsets_m(n_targets: int = 8, radius_m: float = REACH_RADIUS_M) -> FloatArray:
    """End points equally spaced on a horizontal circle, starting along +x. Shape (n, 3)."""
    angles = 2.0 * np.pi * np.arange(n_targets) / n_targets
    return np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), 0 * angles], axis=1)


def reach_dmp(robot: Robot, offset_m: ArrayLike, duration_s: float = REACH_DURATION_S) -> Dmp:
    """DMP of a minimum-jerk reach from the home end-effector position by ``offset_m``."""
    home = robot.home_ee_position_m()
    times, positions = min_jerk_demo(home, home + np.asarray(offset_m, dtype=float), duration_s)
    return Dmp.fit(times, positions)


def plans_for(robot: Robot, dmps: Sequence[Dmp], n_basis: int = 30) -> list[ExecutionPlan]:
    return [ExecutionPlan(dmp, robot.timestep_s, n_basis=n_basis) for dmp in dmps]


def make_engine(
    robot: Robot,
    engine: str = DEFAULT_ENGINE,
    *,
    gains: ImpedanceGains | None = None,
    learning: LearningGains | None = None,
    payload_kg: float = 0.0,
    nthread: int = 1,
    learn_in_contact: bool = True,
) -> ExactEngine:
    """The engine ``engine`` on the robot with ``gains`` (default: its low preset);
    ``learn_in_contact`` False: the opt-in of :class:`ExactEngine`."""
    if engine not in ENGINES:
        raise InvalidInputError("engine", f"must be one of {tuple(ENGINES)}, got {engine!r}")
    plant = ImpedancePlant(robot, gains or robot.gains["low"], payload_kg)
    return ExactEngine(
        plant,
        learning or learning_gains(robot),
        nthread=nthread,
        backend=ENGINES[engine],
        learn_in_contact=learn_in_contact,
    )
