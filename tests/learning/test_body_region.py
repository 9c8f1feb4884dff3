"""The obstacle's contact is ISO/TS 15066's spring: statics and impact as k [N/m] predicts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from server.learning.errors import InvalidInputError
from server.learning.robots import load_robot
from server.learning.robots.body_region import (
    LOWER_ARM_N_PER_M,
    SPRING_SOLIMP,
    effective_mass_kg,
    spring_solref,
)

MASS_KG = 1.8
K_N_PER_M = LOWER_ARM_N_PER_M


def _slider(solref: np.ndarray) -> mujoco.MjModel:
    """A sphere of MASS_KG on a frictionless x slide, a wall 0.5 mm ahead of it."""
    contact = f'solref="{solref[0]} {solref[1]}" solimp="{" ".join(str(v) for v in SPRING_SOLIMP)}"'
    return mujoco.MjModel.from_xml_string(
        f"""<mujoco><option timestep="0.001"><flag gravity="disable"/></option><worldbody>
        <geom type="box" size="0.05 0.1 0.1" pos="0.0805 0 0" {contact} contype="0"
              conaffinity="1" priority="1"/>
        <body><joint name="x" type="slide" axis="1 0 0"/>
          <geom type="sphere" size="0.03" mass="{MASS_KG}" contype="1" conaffinity="0"/>
        </body></worldbody><actuator><motor joint="x"/></actuator></mujoco>"""
    )


def _run(model: mujoco.MjModel, v0_m_s: float, push_n: float, steps: int) -> tuple:
    data = mujoco.MjData(model)
    data.qvel[0], data.ctrl[0] = v0_m_s, push_n
    force, x = [], []
    for _ in range(steps):
        mujoco.mj_step(model, data)
        f = np.zeros(6)
        total = 0.0
        for i in range(data.ncon):
            mujoco.mj_contactForce(model, data, i, f)
            total += f[0]
        force.append(total)
        x.append(data.qpos[0] - 0.0005)  # penetration past the wall's face [m]
    return np.array(force), np.array(x)


def test_an_impact_peaks_at_v_sqrt_k_m() -> None:
    """ISO/TS 15066's transient: F = v sqrt(k m) (measured: 0.03 % under, at 0.256 m/s)."""
    force, _ = _run(_slider(spring_solref(K_N_PER_M, MASS_KG)), 0.256, 0.0, 200)
    expected = 0.256 * np.sqrt(K_N_PER_M * MASS_KG)
    assert force.max() == pytest.approx(expected, rel=0.01)


def test_a_steady_push_compresses_it_by_f_over_k() -> None:
    """300 N held (damped to rest): 7.5 mm, k within 1 % (measured 40,040 N/m)."""
    solref = spring_solref(K_N_PER_M, MASS_KG, damping_ratio=1.0)
    force, x = _run(_slider(solref), 0.0, 300.0, 3000)
    assert force[-500:].mean() == pytest.approx(300.0, rel=1e-3)
    assert 300.0 / x[-500:].mean() == pytest.approx(K_N_PER_M, rel=0.01)


def test_the_obstacle_is_that_spring_for_the_arm_where_it_touches() -> None:
    scene = load_robot("coman_arm_obstacle")
    geom = scene.model.geom("obstacle")
    mass = -K_N_PER_M / float(geom.solref[0])  # K = k / m_eff
    assert 1.0 < mass < 3.0  # kg: coman_arm's hand along +x at 8 cm (measured 1.78)
    assert np.allclose(geom.solimp[:3], SPRING_SOLIMP[:3]) and int(geom.priority[0]) == 1
    home = effective_mass_kg(load_robot("coman_arm"), scene.home_qpos, [1.0, 0.0, 0.0])
    assert abs(home - mass) > 0.1  # the posture matters (home: 1.34 kg), so it is the touch's


def test_bad_spring_parameters_are_named() -> None:
    with pytest.raises(InvalidInputError, match="stiffness_n_per_m"):
        spring_solref(0.0, 1.0)
    with pytest.raises(InvalidInputError, match="damping_ratio"):
        spring_solref(1.0, 1.0, damping_ratio=float("nan"))
