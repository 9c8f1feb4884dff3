"""Start postures and path checks (server/learning/workspace.py, path_check.py): how long they take.

Per robot: ``workspace_start_posture_ms_<robot>`` the median time of one start posture by IK
(starts 3-8 cm from home in six directions); ``workspace_check_path_ms_<duration>s_<robot>``
the time of a path check of a 14 cm reach through a via point (a curved path) lasting 1, 3
and 10 s at the robot's 1 ms step (1,000 to 10,000 samples; the rollout is not counted),
``..._rollout_ms_...`` the DMP rollout to that path, ``..._every_sample_ms_...`` the same
tracking with every sample checked (no subsample) and ``..._full_ik_ms_...`` one full IK
per sample on 40 samples, as experiments/reachability.py does. Times are the best of 3.
"""

from __future__ import annotations

import os
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from server.experiments.matrix import Movement
from server.experiments.reachability import reachable
from server.learning.path_check import check_path
from server.learning.robots import Robot, load_robot
from server.learning.workspace import start_posture

ROBOTS = ("coman_arm", "iiwa14")
DURATIONS_S = (1.0, 3.0, 10.0)
STARTS_M = (
    (0.03, 0.0, 0.0),
    (0.0, -0.05, 0.0),
    (0.0, 0.0, 0.08),
    (-0.05, 0.0, 0.0),
    (0.0, 0.05, 0.0),
    (0.04, -0.04, -0.04),
)


def _best_ms(work: Callable[..., object], *args: Any, repeat: int = 3, **kwargs: Any) -> float:
    """The fastest of ``repeat`` calls of ``work(*args, **kwargs)`` [ms]."""
    best = float("inf")
    for _ in range(repeat):
        started = time.perf_counter()
        work(*args, **kwargs)
        best = min(best, time.perf_counter() - started)
    return best * 1e3


def _robot_figures(robot: Robot) -> dict[str, float]:
    name, dt = robot.name, robot.timestep_s
    home = robot.home_ee_position_m()
    times = [_best_ms(start_posture, robot, home + np.asarray(s)) for s in STARTS_M]
    figures = {f"workspace_start_posture_ms_{name}": statistics.median(times)}
    for duration in DURATIONS_S:
        arc = Movement("arc", (0.14, 0.0, 0.0), duration_s=duration, via_m=(0.07, 0.06, 0.0))
        dmp = arc.dmp(robot)
        key = f"{duration:g}s_{name}"
        path = dmp.rollout(dt).p_d
        q0 = start_posture(robot, path[0]).require()
        assert check_path(robot, path, q0).reachable, key
        figures[f"workspace_check_path_ms_{key}"] = _best_ms(check_path, robot, path, q0)
        figures[f"workspace_rollout_ms_{key}"] = _best_ms(dmp.rollout, dt)
        figures[f"workspace_check_path_every_sample_ms_{key}"] = _best_ms(
            check_path, robot, path, q0, spacing_m=1e-12, repeat=1
        )
        figures[f"workspace_full_ik_ms_{key}"] = _best_ms(reachable, robot, path, repeat=1)
    return figures


def run() -> dict[str, Any]:
    os.environ.setdefault("MENAGERIE_ROOT", str(os.path.abspath("../shared/menagerie")))
    figures: dict[str, Any] = {}
    for name in ROBOTS:
        figures.update(_robot_figures(load_robot(name)))
    return figures
