"""Position inverse kinematics of a robot's end-effector site (postures, workspace checks)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike

from server.learning.robots.robot import Robot
from server.learning.validation import FloatArray, finite_array


def site_jacobian(model: mujoco.MjModel, data: mujoco.MjData, site_id: int) -> FloatArray:
    """Translational Jacobian of a site, world frame. Shape (3, nv) [m/rad].

    Needs ``data`` after mj_kinematics + mj_comPos (or mj_forward).
    """
    jacp = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jacp, None, site_id)
    return jacp


def joint_limits_rad(model: mujoco.MjModel) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) Shape (njnt,) [rad]: -inf/+inf for an unlimited joint, whose range
    MuJoCo leaves at [0, 0] (a registered arm's continuous joints, e.g. the Kinova Gen3's)."""
    limited = np.asarray(model.jnt_limited, dtype=bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf)
    return lo, hi


@dataclass(frozen=True)
class IkResult:
    """``qpos`` Shape (nq,) [rad]; ``error_m`` final position error norm [m]."""

    qpos: FloatArray
    error_m: float
    iterations: int

    def joint_margins_rad(self, model: mujoco.MjModel) -> FloatArray:
        """Distance of each joint to its nearer limit. Shape (nq,) [rad] (hinge joints only;
        inf for an unlimited one)."""
        lo, hi = joint_limits_rad(model)
        return np.asarray(np.minimum(self.qpos - lo, hi - self.qpos))


def solve_position_ik(
    robot: Robot,
    p_target_m: ArrayLike,
    *,
    q_init: ArrayLike | None = None,
    q_rest: ArrayLike | None = None,
    damping: float = 1e-3,
    posture_gain: float = 0.1,
    tol_m: float = 1e-7,
    max_iter: int = 500,
) -> IkResult:
    """Damped least squares on the ee site to ``p_target_m`` Shape (3,) (base frame) [m].

    Redundant DOF are pulled toward ``q_rest`` (default home) through the Moore-Penrose null
    space, so the solution is the posture a low-gain null-space damping would keep near.
    Joint limits are enforced by clipping each iterate.
    """
    model = robot.model
    target = robot.base_to_world(finite_array("p_target_m", p_target_m, (3,)))
    q = np.array(robot.home_qpos if q_init is None else q_init, dtype=np.float64)
    q_rest_arr = np.array(robot.home_qpos if q_rest is None else q_rest, dtype=np.float64)
    lo, hi = joint_limits_rad(model)
    data = mujoco.MjData(model)
    site_id = robot.ee_site_id
    err = np.inf
    for it in range(max_iter):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        e = target - data.site_xpos[site_id]
        err = float(np.linalg.norm(e))
        if err < tol_m:
            return IkResult(q, err, it)
        J = site_jacobian(model, data, site_id)
        dq = J.T @ np.linalg.solve(J @ J.T + damping**2 * np.eye(3), e)
        # The exact projector (not the controller's damped one): the IK converges to 1e-7 m.
        N = np.eye(model.nv) - np.linalg.pinv(J) @ J
        dq += N @ (posture_gain * (q_rest_arr - q))
        q = np.clip(q + dq, lo, hi)
    return IkResult(q, err, max_iter)
