"""What bounds Exp. 2's cold / warm ratio? Two measurements per robot, beside ``warm_oracle``.

1. Per reach target, the mean tracking error of one execution from a zero TP with eq. 10 off
   (what a generalized estimate is compared with: ``check_first`` runs it with the weights
   fixed) and with eq. 10 on from P_0 (a cold start's first execution, which learns as it
   goes), beside the error of the GPR estimate's fixed execution in the ``expand`` protocol.
2. The ``expand`` protocol on the arm with every joint's Coulomb friction (MuJoCo
   ``frictionloss``) scaled by each factor given: does the friction set the ratio?

Not a ``make bench`` suite (it prints, it keeps no figure):
``python -m bench.warm_bounds coman_arm 1,0`` (robot, then the friction scalings).
"""

from __future__ import annotations

import dataclasses
import json
import sys

import mujoco

from server.experiments.expand import ExpandReport, run_expand
from server.experiments.reach import reach_offsets_m
from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig
from server.learning.rls import RecursiveRegression
from server.learning.robots import Robot, load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for


def zero_tp_errors_mm(robot: Robot) -> dict[str, list[float]]:
    """One execution per target from a zero TP, eq. 10 off and on [mm mean error]."""
    config = LearningConfig()
    plans = plans_for(robot, [reach_dmp(robot, o) for o in reach_offsets_m(8)])
    errors: dict[str, list[float]] = {}
    with make_engine(robot, nthread=2) as engine:
        n_joints = engine.plant.n_joints
        for key, learning in (("fixed", False), ("learning", True)):
            regressions = [
                RecursiveRegression(p.zero_tp(n_joints).w, P0=config.p0, lam=config.lam)
                for p in plans
            ]
            records = engine.run(plans, regressions, [learning] * len(plans))
            errors[key] = [round(r.mean_error_m * 1e3, 2) for r in records]
    return errors


def with_friction_scaled(robot: Robot, scale: float) -> Robot:
    """``robot`` with every joint's frictionloss multiplied by ``scale`` (a what-if model)."""

    def spec() -> mujoco.MjSpec:
        model = robot.spec_factory()
        for joint in model.joints:
            joint.frictionloss = joint.frictionloss * scale
        return model

    return dataclasses.replace(robot, spec_factory=spec)


def warm_first_by_target_mm(report: ExpandReport) -> list[float]:
    """The GPR estimate's fixed execution per target [mm]; the first target's is cold."""
    by_target = dict(zip(report.order, report.warm, strict=True))
    return [round(by_target[i].result.trace[0].mean_error_m * 1e3, 2) for i in sorted(by_target)]


def run(robot_name: str, friction_scales: list[float]) -> dict[str, object]:
    robot = load_robot(robot_name)
    figures: dict[str, object] = {"robot": robot_name}
    figures["zero_tp_first_execution_mm"] = zero_tp_errors_mm(robot)
    for scale in friction_scales:
        report = run_expand(with_friction_scaled(robot, scale))
        figures[f"expand_frictionloss_x{scale:g}"] = {
            "cold_iterations": report.cold_iterations,
            "warm_iterations": report.warm_iterations,
            "ratio": round(report.ratio, 3),
            "interior_iterations": report.interior.result.iterations,
            "warm_first_by_target_mm": warm_first_by_target_mm(report),
        }
    return figures


if __name__ == "__main__":
    name = sys.argv[1] if len(sys.argv) > 1 else "coman_arm"
    scales = [float(s) for s in sys.argv[2].split(",")] if len(sys.argv) > 2 else [1.0, 0.0]
    print(json.dumps(run(name, scales), indent=2))
