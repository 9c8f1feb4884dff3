"""Shared set-up of the protocols: demonstrations, plans, engines, per-robot learning gains."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.batched import BatchedEngine
from server.learning.sim.online import OnlineEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.signal import LearningGains
from server.learning.validation import FloatArray

#: eq. 13 gains per robot, tuned on the reach protocol: 0.8 times the low preset's K_p and
#: K_d, so the batched engine reads eps off the actuator-torque sensors (feedback-error
#: learning, sim/batched.py). The batched engine adds a 50 ms lead (sim/signal.py); the
#: online engine runs eq. 13 as is.
LEARNING_GAINS: dict[str, LearningGains] = {
    "coman_arm": LearningGains(alpha_t=400.0, beta_t=32.0, lead_s=0.05),
    "iiwa14": LearningGains(alpha_t=2400.0, beta_t=240.0, lead_s=0.05),
}
ENGINES = ("batched", "online")
REACH_RADIUS_M = 0.14
REACH_DURATION_S = 1.0
DEMO_RATE_HZ = 1000.0


def learning_gains(robot: Robot, engine: str) -> LearningGains:
    gains = LEARNING_GAINS.get(robot.name, LearningGains(400.0, 35.0, 0.05))
    return gains if engine == "batched" else LearningGains(gains.alpha_t, gains.beta_t)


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
    engine: str = "batched",
    *,
    gains: ImpedanceGains | None = None,
    learning: LearningGains | None = None,
    payload_kg: float = 0.0,
    nthread: int = 1,
) -> BatchedEngine | OnlineEngine:
    if engine not in ENGINES:
        raise InvalidInputError("engine", f"must be one of {ENGINES}, got {engine!r}")
    gains = gains or robot.gains["low"]
    learning = learning or learning_gains(robot, engine)
    if engine == "batched":
        return BatchedEngine(ImpedancePlant(robot, gains, payload_kg), learning, nthread=nthread)
    plant = ImpedancePlant(robot, gains, payload_kg, nullspace_as_joint_damping=False)
    return OnlineEngine(plant, learning)
