"""Experiment 2, the `expand` protocol (Fig. 4, Fig. 5): learning from zero vs. with GPR.

(a) cold: each of the 8 reach targets learned from a zero TP; (b) warm: the same 8 learned
one after another, each starting from the GPR estimate over those learned before; then a 9th
query between two learned ones (14 cm at 22.5 degrees) generalized from all 8.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.experiments.reach import REACH_RADIUS_M, reach_offsets_m
from server.learning.demos import reach_dmp
from server.learning.dmp import Dmp
from server.learning.expansion import ExpansionStep, expand
from server.learning.gpr.space import GOAL_OFFSET_2D
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.robots import Robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for
from server.learning.validation import FloatArray

#: Learning order of the warm run. Fig. 4's Roman numerals are not legible in our copy of
#: the paper; we alternate opposite sides so each new query is as far as possible from what
#: is known (0 deg, 180, 90, 270, then the diagonals; docs/decisions/exp2-learning-order.md).
WARM_ORDER = (0, 4, 2, 6, 1, 5, 3, 7)
INTERIOR_ANGLE_RAD = np.pi / 8  # 22.5 degrees, between targets 0 and 1


@dataclass(frozen=True)
class ExpandReport:
    robot: str
    e_c_mean_m: float
    offsets_m: FloatArray
    cold: tuple[LearningResult, ...] = field(repr=False)
    warm: tuple[ExpansionStep, ...] = field(repr=False)
    order: tuple[int, ...]
    interior: ExpansionStep = field(repr=False)
    plans: tuple[ExecutionPlan, ...] = field(repr=False)

    @property
    def cold_iterations(self) -> list[int]:
        return [result.iterations for result in self.cold]

    @property
    def warm_iterations(self) -> list[int]:
        """Per target (index of ``offsets_m``), not per order position."""
        by_target = dict(zip(self.order, self.warm, strict=True))
        return [by_target[i].result.iterations for i in range(len(self.order))]

    @property
    def ratio(self) -> float:
        warm = sum(self.warm_iterations)
        return float("inf") if warm == 0 else sum(self.cold_iterations) / warm

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "e_c": self.cold[0].e_c,
            "e_c_mean_error_m": self.e_c_mean_m,
            "targets_m": self.offsets_m.tolist(),
            "cold": {
                "iterations": self.cold_iterations,
                "executions": [result.executions for result in self.cold],
                "mean_error_m": [[log.mean_error_m for log in r.trace] for r in self.cold],
            },
            "warm": {
                "iterations": self.warm_iterations,
                "executions": [step.result.executions for step in self.warm],
                "order": list(self.order),
                "provenance": [step.provenance for step in self.warm],
                "initial_std": [step.initial_std for step in self.warm],
                "variance_ratio": [step.initial_variance_ratio for step in self.warm],
                "mean_error_m": [[log.mean_error_m for log in s.result.trace] for s in self.warm],
            },
            "ratio": self.ratio,
            "interior": {
                "query": self.interior.query.tolist(),
                "iterations": self.interior.result.iterations,
                "executions": self.interior.result.executions,
                "mean_error_m": self.interior.result.trace[0].mean_error_m,
                "final_mean_error_m": self.interior.result.final.mean_error_m,
                "provenance": self.interior.provenance,
                "variance_ratio": self.interior.initial_variance_ratio,
            },
        }


def _offset(c: FloatArray) -> FloatArray:
    return np.array([c[0], c[1], 0.0])


def run_expand(
    robot: Robot,
    *,
    config: LearningConfig | None = None,
    order: Sequence[int] = WARM_ORDER,
    nthread: int = 2,
    iter_callback: Callable[[str, int, int, IterationLog], None] | None = None,
) -> ExpandReport:
    config = config or LearningConfig()
    offsets = reach_offsets_m(8)
    dmps = {i: reach_dmp(robot, offsets[i]) for i in range(len(offsets))}
    plans = plans_for(robot, [dmps[i] for i in range(len(offsets))])
    plan_by_query = {tuple(offsets[i, :2]): plans[i] for i in range(len(offsets))}

    def plan_for(c: FloatArray, _: Dmp | None) -> ExecutionPlan:
        # The task's own DMP (the demonstration of that goal); GPR supplies the TP.
        known = plan_by_query.get(tuple(c))
        return known if known is not None else plans_for(robot, [reach_dmp(robot, _offset(c))])[0]

    def tagged(tag: str) -> Callable[[int, int, IterationLog], None] | None:
        if iter_callback is None:
            return None
        return lambda i, it, log: iter_callback(tag, i, it, log)

    with make_engine(robot, nthread=nthread) as engine:
        cold = learn(engine, plans, config=config, iter_callback=tagged("cold"))
        queries = [offsets[i, :2] for i in order]
        warm = expand(
            engine, GOAL_OFFSET_2D, queries, plan_for, config=config, iter_callback=tagged("warm")
        )
        database = [step.cmp for step in warm if step.cmp is not None]
        angle = INTERIOR_ANGLE_RAD
        interior_c = REACH_RADIUS_M * np.array([np.cos(angle), np.sin(angle)])
        (interior,) = expand(
            engine,
            GOAL_OFFSET_2D,
            [interior_c],
            plan_for,
            database=database,
            config=config,
            iter_callback=tagged("interior"),
        )
    return ExpandReport(
        robot=robot.name,
        e_c_mean_m=config.mean_error_m,
        offsets_m=offsets,
        cold=tuple(cold),
        warm=tuple(warm),
        order=tuple(order),
        interior=interior,
        plans=tuple(plans),
    )
