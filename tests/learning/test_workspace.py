"""The path check (server/learning/path_check.py): the first sample a path fails at, and why;
its subsample and the bound between checked samples; the postures it tracks."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning.demos import reach_dmp
from server.learning.kinematics import JOINT_MARGIN_RAD
from server.learning.path_check import (
    CHECK_SPACING_M,
    REACH_TOLERANCE_M,
    check_path,
    checked_samples,
)
from server.learning.robots import load_robot
from server.learning.sim.plan import ExecutionPlan
from tests.utils import iiwa_or_skip


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


def _path(robot, offset_m, duration_s: float = 1.0):
    return ExecutionPlan(reach_dmp(robot, np.asarray(offset_m), duration_s), robot.timestep_s).p_d_m


@pytest.mark.parametrize(
    ("offset_m", "reason"),
    [
        ((0.5, 0.0, 0.0), "singular"),  # forward, beyond the stretched arm
        ((0.0, 0.5, 0.0), "joint_limit"),  # inward across the body: shoulder roll
        ((-0.15, 0.1, 0.2), "joint_limit"),  # up to the shoulder: the elbow folds to its limit
    ],
)
def test_an_unreachable_path_names_its_first_failing_sample(coman, offset_m, reason) -> None:
    """The sample named is the first that fails: tracking every sample (no subsample) fails
    at the same one, and the path up to it passes."""
    path = _path(coman, offset_m)
    check = check_path(coman, path, coman.home_qpos, dt_s=coman.timestep_s)
    assert check.failure is not None
    failure = check.failure
    assert failure.reason == reason, failure.message()
    every = check_path(coman, path, coman.home_qpos, spacing_m=1e-12)
    assert every.failure is not None and every.failure.index == failure.index
    assert check_path(coman, path[: failure.index], coman.home_qpos).reachable
    np.testing.assert_array_equal(failure.target_m, path[failure.index])
    message = failure.message()
    assert message.startswith(f"sample {failure.index} (t = {failure.index * 1e-3:.3f} s) at (")
    if reason == "joint_limit":
        assert "out of reach by" in message and "is at its limit" in message


def test_checked_samples_are_at_most_the_spacing_apart_along_the_path(coman) -> None:
    path = _path(coman, (0.1, -0.1, 0.05), 2.0)
    checked = checked_samples(path)
    assert checked[0] == 0 and checked[-1] == len(path) - 1
    length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    gaps = np.diff(length[checked])
    adjacent = np.diff(checked) == 1
    assert np.all(adjacent | (gaps <= CHECK_SPACING_M))  # the bound between checked samples
    assert len(checked) < len(path) / 20  # measured 76 of 2000 samples for this 15 cm


@pytest.mark.parametrize("name", ["coman_arm", "iiwa14"])
def test_a_reachable_path_is_tracked_within_tolerance_and_limits(name) -> None:
    robot = load_robot(name) if name == "coman_arm" else iiwa_or_skip()
    path = _path(robot, (0.1, 0.1, 0.0), 3.0)
    check = check_path(robot, path, robot.home_qpos)
    assert check.reachable and check.failure is None
    assert len(check.checked) == len(check.postures_rad) >= 2
    for index, q in zip(check.checked, check.postures_rad, strict=True):
        assert np.linalg.norm(robot.ee_position_m(q) - path[index]) <= REACH_TOLERANCE_M
    assert check.max_error_m <= REACH_TOLERANCE_M  # 0.1 mm
    assert check.min_margin_rad >= JOINT_MARGIN_RAD - 1e-12
    assert check.min_sigma_m > 0.05  # m/rad: measured 0.077 (coman_arm), 0.26 (iiwa14)


def test_bad_input_is_named(coman) -> None:
    with pytest.raises(ValueError, match="q_start"):
        check_path(coman, _path(coman, (0.1, 0.0, 0.0)), np.zeros(3))
    with pytest.raises(ValueError, match="path_m"):
        check_path(coman, np.full((4, 3), np.nan), coman.home_qpos)
