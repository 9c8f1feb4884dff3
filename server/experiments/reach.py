"""Experiment 1, the `reach` protocol: 8 reaches on a 14 cm circle, each learned from zero."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from server.learning.demos import reach_dmp
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.params import DEFAULT_ENGINE
from server.learning.robots import Robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for
from server.learning.validation import FloatArray

REACH_RADIUS_M = 0.14


def reach_offsets_m(n_targets: int = 8, radius_m: float = REACH_RADIUS_M) -> FloatArray:
    """End points equally spaced on a horizontal circle, starting along +x. Shape (n, 3)."""
    angles = 2.0 * np.pi * np.arange(n_targets) / n_targets
    return np.stack([radius_m * np.cos(angles), radius_m * np.sin(angles), 0 * angles], axis=1)


@dataclass(frozen=True)
class ReachReport:
    robot: str
    engine: str
    e_c_mean_m: float
    offsets_m: FloatArray
    plans: tuple[ExecutionPlan, ...] = field(repr=False)
    results: tuple[LearningResult, ...] = field(repr=False)
    low_kp: float
    stiff_kp_for_same_accuracy: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "e_c": self.results[0].e_c,
            "e_c_mean_error_m": self.e_c_mean_m,
            "engine": self.engine,
            "targets": [
                {
                    "goal_offset_m": offset.tolist(),
                    "iterations": result.iterations,
                    "executions": result.executions,
                    "converged": result.converged,
                    "stop_reason": result.stop_reason,
                    "initial_mean_error_m": result.trace[0].mean_error_m,
                    "final_mean_error_m": result.final.mean_error_m,
                    "final_max_error_m": result.final.max_error_m,
                    "e_p": [log.e_p for log in result.trace],
                }
                for offset, result in zip(self.offsets_m, self.results, strict=True)
            ],
            "stiff_kp_for_same_accuracy": self.stiff_kp_for_same_accuracy,
            "low_kp": self.low_kp,
            "kp_ratio": self.low_kp / self.stiff_kp_for_same_accuracy,
        }


def stiffness_for_accuracy(
    robot: Robot, plans: list[ExecutionPlan], target_mean_error_m: float, *, nthread: int = 1
) -> float:
    """Smallest K_p [N/m] at which the zero-TP execution of every plan is within the target.

    K_d is scaled with sqrt(K_p) to keep the damping ratio of the low preset. Bisection on
    log K_p between the low preset and 1000x it; executions are batched.
    """
    low = robot.gains["low"]

    def worst_error(factor: float) -> float:
        gains = replace(
            low, kp_n_per_m=low.kp_n_per_m * factor, kd_ns_per_m=low.kd_ns_per_m * np.sqrt(factor)
        )
        with make_engine(robot, gains=gains, nthread=nthread) as engine:
            records = engine.execute(plans, [p.zero_tp(robot.dof) for p in plans])
        return max(r.mean_error_m if r.is_finite() else np.inf for r in records)

    lo, hi = 0.0, 3.0  # log10 of the factor
    if worst_error(10.0**hi) > target_mean_error_m:
        return float("inf")
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        if worst_error(10.0**mid) <= target_mean_error_m:
            hi = mid
        else:
            lo = mid
    return float(low.kp_n_per_m * 10.0**hi)


def run_reach(
    robot: Robot,
    *,
    engine: str = DEFAULT_ENGINE,
    config: LearningConfig | None = None,
    nthread: int = 2,
    n_targets: int = 8,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
) -> ReachReport:
    config = config or LearningConfig()
    offsets = reach_offsets_m(n_targets)
    plans = plans_for(robot, [reach_dmp(robot, offset) for offset in offsets])
    with make_engine(robot, engine, nthread=nthread) as sim:
        results = learn(sim, plans, config=config, iter_callback=iter_callback)
    achieved = max(result.final.mean_error_m for result in results)
    stiff_kp = stiffness_for_accuracy(robot, plans, achieved, nthread=nthread)
    return ReachReport(
        robot=robot.name,
        engine=engine,
        e_c_mean_m=config.mean_error_m,
        offsets_m=offsets,
        plans=tuple(plans),
        results=tuple(results),
        low_kp=robot.gains["low"].kp_n_per_m,
        stiff_kp_for_same_accuracy=stiff_kp,
    )
