"""Whether a robot can reach a path at all: joint-limited inverse kinematics along it.

The learning matrix promises convergence on every *reachable* movement; this check says
which ones are, independently of any controller: position IK from the home posture, point
after point, each posture kept ``margin_rad`` away from every joint limit.
"""

from __future__ import annotations

import numpy as np

from server.learning.kinematics import solve_position_ik
from server.learning.robots import Robot
from server.learning.validation import FloatArray

#: A path point counts as reached within this distance [m].
IK_TOLERANCE_M = 5e-4


def reachable(
    robot: Robot, path_m: FloatArray, *, margin_rad: float = 0.05, n_points: int = 40
) -> bool:
    """Whether ``n_points`` points of ``path_m`` Shape (L, 3) (base frame) are all reached
    within IK_TOLERANCE_M by postures at least ``margin_rad`` inside the joint ranges."""
    q = robot.home_qpos
    for target in path_m[np.linspace(0, len(path_m) - 1, n_points).astype(int)]:
        result = solve_position_ik(robot, target, q_init=q, tol_m=1e-5, max_iter=200)
        if result.error_m > IK_TOLERANCE_M:
            return False
        if np.min(result.joint_margins_rad(robot.model)) < margin_rad:
            return False
        q = result.qpos
    return True
