"""The learning matrix on both robots: does the default learning converge on the movements
users bring (server/experiments/matrix.py), and in how many executions?

Every movement is learned from a zero TP with the robot's defaults (exact engine, e_c = 1 mm
mean error, at most 15 executions, the check of the converged TP included), every execution
from rest at the IK posture of the movement's start. A movement counts only where it is
reachable: its path tracked from that posture inside the joint margins, away from singular
postures (``server.learning.path_check.check_path``).

Keys: ``learning_matrix_converged`` (fraction of reachable movements that met e_c within 15
executions), ``learning_matrix_diverged`` (fraction that stopped as diverged),
``learning_matrix_median_executions``, ``learning_matrix_max_executions`` (over the converged
ones), ``learning_matrix_movements``; the same per robot with the robot's name appended; and
``learning_matrix_rows``, one row per movement and robot.
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np

from server.experiments.matrix import run_matrix
from server.learning.path_check import check_path
from server.learning.robots import load_robot

ROBOTS = ("coman_arm", "iiwa14")


def _summary(rows: list[dict[str, Any]]) -> dict[str, float]:
    done = [r for r in rows if r["reachable"]]
    executions = [r["executions"] for r in done if r["converged"]]
    return {
        "converged": sum(r["converged"] for r in done) / max(1, len(done)),
        "diverged": sum(r["stop_reason"].startswith("diverged") for r in done) / max(1, len(done)),
        "median_executions": float(np.median(executions)) if executions else float("nan"),
        "max_executions": float(max(executions)) if executions else float("nan"),
        "movements": float(len(done)),
    }


def run() -> dict[str, Any]:
    os.environ.setdefault("MENAGERIE_ROOT", str(os.path.abspath("../shared/menagerie")))
    every: list[dict[str, Any]] = []
    figures: dict[str, Any] = {}
    for name in ROBOTS:
        robot = load_robot(name)
        started = time.perf_counter()
        rows = []
        for row in run_matrix(robot):
            plan = row.movement.plan(robot)
            reachable = check_path(robot, plan.p_d_m, plan.start_qpos(robot)).reachable
            rows.append({"robot": name, "reachable": reachable, **row.to_dict()})
        figures[f"learning_matrix_s_{name}"] = time.perf_counter() - started
        for key, value in _summary(rows).items():
            figures[f"learning_matrix_{key}_{name}"] = value
        every.extend(rows)
    for key, value in _summary(every).items():
        figures[f"learning_matrix_{key}"] = value
    figures["learning_matrix_rows"] = every
    return figures
