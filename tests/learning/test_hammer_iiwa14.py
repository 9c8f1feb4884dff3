"""iiwa14's hammer learned on the table (issue 25): with the engine's anti-windup it converges;
with eq. 10 as written its weights run away at the first impact, far past the motors."""

from __future__ import annotations

import numpy as np
import pytest

from server.experiments.hammer import (
    PRE_CONTACT_MEAN_ERROR_M,
    _window_config,
    pre_contact_steps,
    strike_dmp,
    table_top_z_m,
)
from server.experiments.scored import ScoredEngine
from server.learning.learner import LearningConfig, learn
from server.learning.params import learning_params
from server.learning.robots import load_robot
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant


def _learn_hammer(*, anti_windup: bool, max_iterations: int):
    arm, scene = load_robot("iiwa14"), load_robot("iiwa14_hammer")
    plan = ExecutionPlan(strike_dmp(scene), scene.timestep_s)
    n_pre = pre_contact_steps(plan, table_top_z_m(scene))
    window = _window_config(LearningConfig(max_iterations=max_iterations), n_pre, plan.n_steps)
    plant = ImpedancePlant(scene, arm.gains["low"])
    learning = learning_params(arm).gains
    with ScoredEngine(plant, learning, scored_steps=n_pre, anti_windup=anti_windup) as sim:
        (result,) = learn(sim, [plan], config=window)
    return result, scene.torque_limit_nm


@pytest.mark.slow
def test_the_hammer_converges_on_the_table_with_anti_windup() -> None:
    result, limit = _learn_hammer(anti_windup=True, max_iterations=15)
    assert result.converged, result.stop_reason
    assert result.iterations <= 5  # measured 3 (5.39 -> 1.78 -> 1.07 -> 0.83 mm pre-contact)
    assert result.final.mean_error_m < PRE_CONTACT_MEAN_ERROR_M
    assert np.all(np.abs(result.tp.w) <= limit[:, None])  # never stored past a motor


@pytest.mark.slow
def test_as_written_eq_10_learns_torques_past_the_motors_at_the_impact() -> None:
    result, limit = _learn_hammer(anti_windup=False, max_iterations=2)
    after_first = result.trace[0].tp_next
    assert after_first is not None
    ratio = float((np.abs(after_first.w) / limit[:, None]).max())
    assert ratio > 5.0  # measured 34.5x a motor's limit after the first execution
