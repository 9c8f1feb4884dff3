"""Where a movement can start: its start posture by IK, and the check of its whole path.

``start_posture(robot, y0)``: the posture every execution of a DMP starting at y0 starts
from, at rest. Damped least squares from the home posture (``kinematics.reach_target``), the
redundant DOF pulled toward home through the null space, the joints kept JOINT_MARGIN_RAD
inside their ranges; it reaches y0 within START_TOLERANCE_M. A start within that tolerance
of the home end effector is the home posture itself, so a movement demonstrated from home
runs exactly as before. ``check_movement(robot, dmp)``: that posture and the path check of
the DMP's rollout (``path_check.check_path``). Deterministic and pure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.kinematics import JOINT_MARGIN_RAD, DlsTracker, ReachFailure, reach_target
from server.learning.path_check import MAX_STEPS, PathCheck, check_path
from server.learning.robots import Robot
from server.learning.validation import FloatArray, finite_array

#: A start posture puts the end effector this close to the DMP's y0 [m].
START_TOLERANCE_M = 1e-4
#: A start posture's solve stops this close to y0 [m] (well inside its tolerance).
_SOLVE_TOL_M = 1e-7
#: A movement's path is checked at the robot's step, or coarser beyond this many samples
#: (a stored demonstration may last up to 1e4 s; a job runs at most 60 s: 60,000 steps).
MAX_CHECK_SAMPLES = 60_000


@dataclass(frozen=True)
class StartPosture:
    """``qpos`` Shape (nq,) [rad] at rest, ``error_m`` its distance to the start [m],
    ``iterations`` of the solve (0: the home posture); ``failure`` None when reached."""

    qpos: FloatArray
    error_m: float
    iterations: int
    failure: ReachFailure | None

    @property
    def reached(self) -> bool:
        return self.failure is None

    def require(self, field: str = "y0") -> FloatArray:
        """``qpos``, or InvalidInputError naming ``field`` with the reason."""
        if self.failure is not None:
            raise InvalidInputError(field, f"the start cannot be reached: {self.failure.message()}")
        return self.qpos


def start_posture(
    robot: Robot,
    p_start_m: ArrayLike,
    *,
    tol_m: float = START_TOLERANCE_M,
    margin_rad: float = JOINT_MARGIN_RAD,
) -> StartPosture:
    """The posture at rest whose end effector is at ``p_start_m`` Shape (3,) (base frame)
    [m] within ``tol_m``, inside the joint ranges by ``margin_rad``, its redundant DOF
    resolved toward home (module docstring). Never raises on an unreachable start: its
    ``failure`` says why (sample 0)."""
    target = finite_array("p_start_m", p_start_m, (3,))
    home = np.array(robot.home_qpos, dtype=np.float64)
    tracker = DlsTracker(robot, margin_rad=margin_rad)
    target_world = robot.base_to_world(target)
    p_home, _ = tracker.evaluate(home)
    inside = bool(np.all(home >= tracker.lo) and np.all(home <= tracker.hi))
    if inside and float(np.linalg.norm(target_world - p_home)) <= tol_m:
        home.setflags(write=False)
        return StartPosture(home, float(np.linalg.norm(target_world - p_home)), 0, None)
    start = np.clip(home, tracker.lo, tracker.hi)
    reach = reach_target(
        tracker, start, target_world, home, steps=MAX_STEPS, stop_m=_SOLVE_TOL_M, tol_m=tol_m
    )
    q = reach.q.copy()
    q.setflags(write=False)
    failure = None
    if reach.failure is not None:
        failure = ReachFailure(0, reach.failure[0], reach.error_m, target, reach.failure[1], 0.0)
    return StartPosture(q, reach.error_m, reach.iterations, failure)


@dataclass(frozen=True)
class MovementCheck:
    """A DMP's start posture ``q0_rad`` Shape (nq,) and the check of its path, rolled out
    at ``dt_s`` (``path`` None when the start already failed); ``failure`` None if both
    pass."""

    q0_rad: FloatArray
    dt_s: float
    path: PathCheck | None
    failure: ReachFailure | None

    @property
    def reachable(self) -> bool:
        return self.failure is None


def check_movement(robot: Robot, dmp: Dmp, *, q_start: ArrayLike | None = None) -> MovementCheck:
    """Whether ``robot`` can run ``dmp`` (3 DOF, base frame): its start posture (``q_start``
    when given, else :func:`start_posture` of y0) and its rollout at the robot's step (at
    ``tau / MAX_CHECK_SAMPLES`` for a longer movement) checked from there."""
    dt = max(robot.timestep_s, dmp.tau_s / MAX_CHECK_SAMPLES)
    if q_start is None:
        start = start_posture(robot, dmp.y0)
        if start.failure is not None:
            return MovementCheck(start.qpos, dt, None, start.failure)
        q0 = start.qpos
    else:
        q0 = finite_array("q_start", q_start, (robot.model.nq,))
    check = check_path(robot, dmp.rollout(dt).p_d, q0, dt_s=dt)
    return MovementCheck(q0, dt, check, check.failure)
