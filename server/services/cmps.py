"""CMP creation rules: where a new CMP's executions start, and that its arm can run it.

A CMP stores its start posture (``start_qpos``): the IK posture of its DMP's start y0
(``server.learning.workspace``). It is computed when the CMP is created and refused, with
the first sample that fails and why, when the arm cannot reach the start or follow the
path; every job then starts its executions there.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.kinematics import ReachFailure
from server.learning.robots import Robot
from server.learning.validation import finite_array
from server.learning.workspace import START_TOLERANCE_M, check_movement, start_posture


def reachable_start_qpos(
    robot: Robot, dmp: Dmp, *, field: str, times_s: Sequence[float] | None = None
) -> list[float]:
    """The start posture of a new CMP of ``dmp`` on ``robot`` Shape (nq,) [rad], as stored;
    InvalidInputError naming ``field`` when the arm cannot reach the start or follow the
    path. ``times_s``: the demonstration's sample times, to name its sample that fails."""
    check = check_movement(robot, dmp)
    if check.failure is not None:
        raise InvalidInputError(field, unreachable_demonstration(robot, check.failure, times_s))
    return [float(q) for q in check.q0_rad]


def unreachable_demonstration(
    robot: Robot, failure: ReachFailure, times_s: Sequence[float] | None = None
) -> str:
    """What a person reads when ``robot`` cannot run a demonstrated movement: the
    demonstration's sample nearest in time to the DMP's failing sample, and why."""
    where = failure.message()
    if failure.index == 0:
        return f"{robot.name} cannot reach the start of the movement: {where}"
    if times_s is None or failure.time_s is None:
        return f"{robot.name} cannot follow the movement: the DMP's path at {where}"
    times = np.asarray(times_s, dtype=np.float64)
    times = times - times[0]
    sample = int(np.argmin(np.abs(times - failure.time_s)))
    return (
        f"{robot.name} cannot follow the demonstration from its sample {sample} "
        f"(t = {times[sample]:.3f} s) on: the DMP's path at {where}"
    )


def imported_start_qpos(robot: Robot, dmp: Dmp, start_qpos: ArrayLike | None) -> list[float] | None:
    """An imported CMP's start posture: the one given (Shape (nq,), inside the joint ranges,
    its end effector within START_TOLERANCE_M of the DMP's y0; else InvalidInputError naming
    ``start_qpos``), else the IK posture of y0, or None where the arm cannot reach it. An
    import stores what it is given, as before start postures: a job refuses the movement
    the arm cannot run, naming the sample that fails."""
    if start_qpos is None:
        start = start_posture(robot, dmp.y0)
        return [float(q) for q in start.qpos] if start.reached else None
    q = finite_array("start_qpos", start_qpos, (robot.model.nq,))
    lo, hi = robot.model.jnt_range.T
    limited = robot.model.jnt_limited.astype(bool)
    if np.any(limited & ((q < lo) | (q > hi))):
        raise InvalidInputError("start_qpos", f"lies outside {robot.name}'s joint ranges")
    gap_m = float(np.linalg.norm(robot.ee_position_m(q) - dmp.y0))
    if gap_m > START_TOLERANCE_M:
        raise InvalidInputError(
            "start_qpos",
            f"puts the end effector {gap_m * 1e3:.2f} mm from the DMP's start y0; a start "
            f"posture reaches it within {START_TOLERANCE_M * 1e3:g} mm",
        )
    return [float(v) for v in q]
