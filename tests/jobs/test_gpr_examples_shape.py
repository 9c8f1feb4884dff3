"""An expand job generalizes only from examples its movements can be regressed with."""

from __future__ import annotations

from server.jobs.gpr_examples import regressing_with
from server.learning.demos import reach_dmp
from server.learning.robots import load_robot
from server.learning.sim.plan import ExecutionPlan
from tests.utils import synthetic_learned_cmp


def test_examples_of_other_basis_counts_are_left_out() -> None:
    robot = load_robot("coman_arm")
    plan = ExecutionPlan(reach_dmp(robot, [0.1, 0.0, 0.0]), robot.timestep_s)  # 30 and 30
    same = [synthetic_learned_cmp([0.1, 0.0]), synthetic_learned_cmp([0.0, 0.1])]
    other_dmp = synthetic_learned_cmp([0.05, 0.0], n_dmp_basis=20)
    other_tp = synthetic_learned_cmp([0.0, 0.05], n_tp_basis=20)
    kept = regressing_with([same[0], other_dmp, same[1], other_tp], plan)
    assert len(kept) == 2 and all(k is s for k, s in zip(kept, same, strict=True))
