"""A quick check that an arm can follow a path (a DMP's rollout at the plan's dt).

The path is tracked from the start posture with a few damped least-squares steps per checked
sample from the previous posture (``kinematics.reach_target``), not one full IK per sample;
a sample that the few steps miss gets a longer solve before it counts as unreachable. The
samples checked are a subsample with a bound: the first and the last sample of every
CHECK_SPACING_M of path length, so every sample lies between two consecutive checked ones at
most CHECK_SPACING_M apart along the path (or next to each other), and an unchecked sample is
within that path length of postures that reach its neighbours inside the joint margins.
Where a checked sample fails, every sample since the last one reached is tracked in turn,
so the failure names the first sample that fails. Deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.kinematics import (
    JOINT_MARGIN_RAD,
    DlsTracker,
    Reach,
    ReachFailure,
    reach_target,
)
from server.learning.robots import Robot
from server.learning.validation import FloatArray, finite_array

#: A path sample counts as reached within this distance [m].
REACH_TOLERANCE_M = 1e-4
#: Path length between checked samples, at most [m] (module docstring).
CHECK_SPACING_M = 4e-3
#: Damped least-squares steps per checked sample before a longer solve is tried.
STEPS_PER_SAMPLE = 3
#: Steps of the longer solve before a sample counts as unreachable.
MAX_STEPS = 200


@dataclass(frozen=True)
class PathCheck:
    """The postures ``postures_rad`` Shape (n, nq) tracked at the ``checked`` path samples
    Shape (n,) (up to the failure), the largest position error among them [m], the smallest
    singular value of J [m/rad] and joint margin [rad] met; ``failure`` None when reachable."""

    checked: np.ndarray
    postures_rad: FloatArray
    max_error_m: float
    min_sigma_m: float
    min_margin_rad: float
    failure: ReachFailure | None

    @property
    def reachable(self) -> bool:
        return self.failure is None


def checked_samples(path_m: FloatArray, spacing_m: float = CHECK_SPACING_M) -> np.ndarray:
    """Indices of the samples a path check tracks: the first and the last sample of every
    ``spacing_m`` of path length. Shape (n,), increasing, 0 and L - 1 included."""
    steps = np.linalg.norm(np.diff(path_m, axis=0), axis=1)
    length = np.concatenate([[0.0], np.cumsum(steps)])
    bins = np.floor(length / spacing_m)
    change = np.flatnonzero(bins[1:] != bins[:-1])
    ends = np.concatenate([[0, path_m.shape[0] - 1], change, change + 1])
    return np.unique(ends)


def check_path(
    robot: Robot,
    path_m: ArrayLike,
    q_start: ArrayLike,
    *,
    dt_s: float | None = None,
    tol_m: float = REACH_TOLERANCE_M,
    margin_rad: float = JOINT_MARGIN_RAD,
    spacing_m: float = CHECK_SPACING_M,
) -> PathCheck:
    """Whether the arm can follow ``path_m`` Shape (L, 3) (base frame) [m] from posture
    ``q_start`` Shape (nq,), each sample within ``tol_m`` at a posture ``margin_rad`` inside
    the joint ranges and not singular (module docstring). ``dt_s``: the path's sample period,
    for the failure's time. Never raises on an unreachable path: its ``failure`` says where."""
    path = finite_array("path_m", path_m, (None, 3))
    if path.shape[0] == 0:
        raise InvalidInputError("path_m", "needs at least one sample")
    q0 = finite_array("q_start", q_start, (robot.model.nq,))
    tracker = DlsTracker(robot, margin_rad=margin_rad)
    targets = robot.base_to_world(path)
    q = np.clip(q0, tracker.lo, tracker.hi)
    checked, postures, errors, sigmas = [], [], [], []
    last = -1  # the last sample reached, and q its posture

    def attempt(k: int, q_from: FloatArray) -> Reach:
        reach = reach_target(
            tracker, q_from, targets[k], q0, steps=STEPS_PER_SAMPLE, stop_m=tol_m, tol_m=tol_m
        )
        if reach.failure is not None and reach.failure[0] != "singular":  # not yet: solve on
            reach = reach_target(
                tracker, reach.q, targets[k], q0, steps=MAX_STEPS, stop_m=tol_m, tol_m=tol_m
            )
        return reach

    failure: ReachFailure | None = None
    for k in checked_samples(path, spacing_m):
        reach = attempt(int(k), q)
        if reach.failure is not None:
            # Where it fails, track every sample since the last one reached: the first that
            # fails is the one named (or the finer tracking gets through and goes on).
            q_fine = q
            for j in range(last + 1, int(k) + 1):
                reach = attempt(j, q_fine)
                if reach.failure is not None:
                    break
                q_fine = reach.q
            if reach.failure is not None:
                time_s = None if dt_s is None else j * dt_s
                reason, detail = reach.failure
                failure = ReachFailure(j, reason, reach.error_m, path[j], detail, time_s)
                break
        q, last = reach.q, int(k)
        checked.append(last)
        postures.append(q)
        errors.append(reach.error_m)
        sigmas.append(reach.sigma_m)
    q_path = np.array(postures).reshape(-1, robot.model.nq)
    range_ = robot.model.jnt_range
    margins = np.minimum(q_path - range_[:, 0], range_[:, 1] - q_path)
    return PathCheck(
        checked=np.array(checked, dtype=int),
        postures_rad=q_path,
        max_error_m=max(errors, default=0.0),
        min_sigma_m=min(sigmas, default=float("nan")),
        min_margin_rad=float(margins.min()) if margins.size else float("nan"),
        failure=failure,
    )
