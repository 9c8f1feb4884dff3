"""A strike at a set speed under two sets of gains: what an impact's force depends on.

The control experiment of the ``hammer`` protocol. The face starts ``GAP_M`` over the table
top, moving straight down at ``speed_m_s``, and the desired path moves with it and stops on
the top, as the clamped demonstration does. The feedforward is the state's bias torque
(gravity and Coriolis, MuJoCo's ``qfrc_bias``): what a perfectly learned TP supplies before
the contact. So two runs at one speed differ only in their gains, and e = e_dot = 0 when the
face touches.

What it shows, on both arms (``tests/learning/test_impact.py``):

- The first-step (raw) peak is the face's momentum over the contact's time constant. It is
  linear in the speed, scales with 1 / timestep (the solver's contact time is two steps),
  and is within a few % for K_p 500 and 15,000 N/m.
- The gains show after the impact: the 10 ms mean and the impulse, which do not depend on
  the timestep.

So at a rigid table a CMP that strikes as fast as the stiff controller hits as hard in the
first step. Its raw peak can only be half the stiff one's if it strikes at half the speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from server.experiments.scored import smoothed_peak_n
from server.learning.errors import InvalidInputError
from server.learning.kinematics import site_jacobian, solve_position_ik
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.plant import ImpedancePlant
from server.learning.validation import positive

#: Height of the face over the table top at the start [m]: 2 mm is under 5 ms at 0.4 m/s,
#: too short for gravity to change the speed (< 0.05 m/s).
GAP_M = 0.002
#: Simulated time [s]: the impact and the 10 ms after it, with margin.
DURATION_S = 0.05
#: Window of the smoothed peak [s], as the protocol's (10 steps at 1 ms).
SMOOTHED_WINDOW_S = 0.01


@dataclass(frozen=True)
class Impact:
    """One strike: the force on the robot, per step, and its summaries."""

    speed_m_s: float
    timestep_s: float
    force_n: np.ndarray

    @property
    def peak_force_n(self) -> float:
        """The largest one-step force [N]."""
        return float(self.force_n.max())

    @property
    def smoothed_peak_n(self) -> float:
        """The largest 10 ms mean [N]."""
        steps = max(1, round(SMOOTHED_WINDOW_S / self.timestep_s))
        return smoothed_peak_n(self.force_n, steps)

    @property
    def impulse_ns(self) -> float:
        return float(self.force_n.sum() * self.timestep_s)


def strike(
    scene: Robot,
    table_top_z_m: float,
    gains: ImpedanceGains,
    speed_m_s: float,
    *,
    timestep_s: float | None = None,
) -> Impact:
    """The face of ``scene`` (a ``*_hammer`` scene) struck onto the table at ``speed_m_s``.

    ``timestep_s``: run at another step than the scene's (the contacts' 2-step time constant
    scales with it). Positions are in the world frame, which is the base frame of both arms.
    """
    positive("speed_m_s", speed_m_s)
    plant = ImpedancePlant(scene, gains)
    model = plant.model
    if timestep_s is not None:
        positive("timestep_s", timestep_s)
        old = model.opt.timestep
        model.opt.timestep = timestep_s
        stiffest = model.geom_solref[:, 0] <= 2.0 * old + 1e-12  # the scene's 2-step contacts
        model.geom_solref[stiffest, 0] = 2.0 * timestep_s
    data = mujoco.MjData(model)
    site = plant.ee_site_id
    start = scene.home_ee_position_m()
    start[2] = table_top_z_m + GAP_M
    posture = solve_position_ik(scene, start)
    if posture.error_m > 1e-5:
        raise InvalidInputError("scene", f"{scene.name}: the face cannot reach the table")
    data.qpos[:] = posture.qpos
    mujoco.mj_forward(model, data)
    down = np.array([0.0, 0.0, -speed_m_s])
    data.qvel[:] = np.linalg.pinv(site_jacobian(model, data, site)) @ down
    mujoco.mj_forward(model, data)
    p0 = data.site_xpos[site].copy()
    dt = model.opt.timestep
    steps = round(DURATION_S / dt)
    force = np.zeros(steps)
    for k in range(steps):
        z_d = p0[2] - speed_m_s * k * dt
        on_top = z_d <= table_top_z_m
        p_d = np.array([p0[0], p0[1], max(z_d, table_top_z_m)])
        v_d = np.zeros(3) if on_top else down
        J = site_jacobian(model, data, site)
        e = p_d - data.site_xpos[site]
        e_dot = v_d - J @ data.qvel
        data.ctrl[:] = plant.law.torque(
            J[None], e[None], e_dot[None], data.qpos[None], data.qvel[None], data.qfrc_bias[None]
        )[0]
        mujoco.mj_step(model, data)
        force[k] = plant.contacts.force_norm_n(model, data)
    if not np.isfinite(force).all():
        raise InvalidInputError("gains", f"the strike at {speed_m_s} m/s diverged")
    return Impact(speed_m_s, dt, force)


@dataclass(frozen=True)
class EqualSpeed:
    """The low gains and the stiff ones, each striking at ``speed_m_s``."""

    low: Impact
    stiff: Impact
    kp_low_n_per_m: float
    kp_stiff_n_per_m: float

    def to_dict(self) -> dict[str, float]:
        low, stiff = self.low, self.stiff
        return {
            "strike_speed_m_s": low.speed_m_s,
            "kp_low_n_per_m": self.kp_low_n_per_m,
            "kp_stiff_n_per_m": self.kp_stiff_n_per_m,
            "peak_force_low_n": low.peak_force_n,
            "peak_force_stiff_n": stiff.peak_force_n,
            "ratio": low.peak_force_n / stiff.peak_force_n,
            "ratio_10ms": low.smoothed_peak_n / stiff.smoothed_peak_n,
            "impulse_low_ns": low.impulse_ns,
            "impulse_stiff_ns": stiff.impulse_ns,
        }


def strikes_at_equal_speed(
    scene: Robot,
    table_top_z_m: float,
    low: ImpedanceGains,
    stiff: ImpedanceGains,
    speed_m_s: float,
) -> EqualSpeed:
    return EqualSpeed(
        strike(scene, table_top_z_m, low, speed_m_s),
        strike(scene, table_top_z_m, stiff, speed_m_s),
        low.kp_n_per_m,
        stiff.kp_n_per_m,
    )
