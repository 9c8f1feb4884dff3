"""A human body region as a MuJoCo contact: ISO/TS 15066's spring, in newtons per metre.

Why. The unforeseen collision is a safety question, and the body a robot hits is a person's.
ISO/TS 15066:2016 (collaborative robots) models a body region as a linear spring, its
effective spring constant (Table A.2; the lower arm and wrist: 40 N/mm), struck by the
robot's effective mass: a transient peak of v sqrt(k m) and, once clamped, whatever the
controller pushes through the spring. A rigid obstacle at a 1 ms step has no such physics:
its first-step force is set by the solver's time constant (``scenes.SCENE_SOLREF``).

How. MuJoCo's contact reference is per unit mass: with the direct solref (-K, -B) the
penetration r obeys r'' = -K r - B r' for any impedance d, and statics hold k / (1 - d)
(tests/learning/test_body_region.py; docs/decisions/body-region-spring.md). So K = k / m_eff,
with m_eff the arm's effective mass along the contact normal at the posture where it
touches, and d = 0.001: a spring of k [N/m] for that arm, there. ISO/TS 15066's model has
no damping; ``damping_ratio`` 0 keeps it so (B = 2 zeta sqrt(K)).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.robots.robot import Robot
from server.learning.validation import FloatArray, finite_array, positive

#: ISO/TS 15066:2016, Table A.2, body region "lower arm and wrist joint": 40 N/mm.
LOWER_ARM_N_PER_M = 40_000.0
#: (d_min, d_max, width, midpoint, power): the impedance d small, so that statics are the
#: spring's too (k / (1 - d)).
SPRING_SOLIMP = (0.001, 0.001, 0.001, 0.5, 2.0)


def effective_mass_kg(robot: Robot, qpos: ArrayLike, normal: ArrayLike) -> float:
    """The mass the end-effector site presents along ``normal`` (unit, world) at ``qpos``:
    1 / (n^T J M^-1 J^T n) [kg], J the site's translational Jacobian."""
    model = robot.model
    q = finite_array("qpos", qpos, (model.nq,))
    n = finite_array("normal", normal, (3,))
    n = n / np.linalg.norm(n)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    jac = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jac, None, robot.ee_site_id)
    row = (n @ jac)[None, :]
    m_inv_row = np.zeros_like(row)
    mujoco.mj_solveM(model, data, m_inv_row, row)
    return float(1.0 / (row @ m_inv_row.T)[0, 0])


def spring_solref(
    stiffness_n_per_m: float, effective_mass: float, damping_ratio: float = 0.0
) -> FloatArray:
    """Direct solref (-K, -B) of a spring of ``stiffness_n_per_m`` against ``effective_mass``
    [kg]; use it with :data:`SPRING_SOLIMP`, on a geom with contact priority."""
    k_n_per_m = positive("stiffness_n_per_m", stiffness_n_per_m)
    k = k_n_per_m / positive("effective_mass", effective_mass)
    if not damping_ratio >= 0.0:
        raise InvalidInputError("damping_ratio", f"must be a number >= 0, got {damping_ratio!r}")
    return np.array([-k, -2.0 * damping_ratio * np.sqrt(k)])
