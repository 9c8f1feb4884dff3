"""The opt-in ``learn_in_contact=False``: eq. 10 stops at an execution's first contact.

Without contact it is the paper's method bit for bit; with it, the weights stop changing at
the first step that ends touching the scene, and a strike learned on its table tracks the
demonstrated strike instead of learning to push into the table."""

from __future__ import annotations

import numpy as np
import pytest

from server.experiments.hammer import pre_contact_steps, strike_dmp, table_top_z_m
from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig, learn
from server.learning.params import LearningParams, learning_params
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for


def _learn_once(robot_name: str, plan: ExecutionPlan, learn_in_contact: bool):
    robot = load_robot(robot_name)
    with make_engine(robot, learn_in_contact=learn_in_contact) as sim:
        (record,) = sim.run([plan], [RecursiveRegression(plan.zero_tp(robot.dof).w)], [True])
    return record


def test_without_contact_it_is_the_paper_bit_for_bit() -> None:
    robot = load_robot("coman_arm")
    (plan,) = plans_for(robot, [reach_dmp(robot, np.array([0.1, 0.1, 0.0]))])
    results = []
    for flag in (True, False):
        with make_engine(robot, learn_in_contact=flag) as sim:
            (result,) = learn(sim, [plan], config=LearningConfig(max_iterations=3))
        results.append(result)
    assert results[0].executions == results[1].executions == 3
    assert np.array_equal(results[0].tp.w, results[1].tp.w)


@pytest.fixture(scope="module")
def strike():
    scene = load_robot("coman_arm_hammer")
    return scene, ExecutionPlan(strike_dmp(scene), scene.timestep_s)


def test_the_weights_stop_at_the_first_contact(strike) -> None:
    """One execution from a zero TP on the table: the paper's eq. 10 goes on learning after
    the face meets the table (step 738); with the opt-in, the 7 bases peaking 50 ms or more
    after it move only through their Gaussians' tails before it (measured: 0.67 N m at most,
    against 18.6 N m)."""
    scene, plan = strike
    paper = _learn_once(scene.name, plan, True)
    free = _learn_once(scene.name, plan, False)
    first = int(np.flatnonzero(free.contact_force_n > 0.0)[0])
    assert first == int(np.flatnonzero(paper.contact_force_n > 0.0)[0])  # same path till then
    assert np.array_equal(free.p_m[: first + 1], paper.p_m[: first + 1])
    peaks_s = plan.times_s[np.argmax(plan.psi_normalized, axis=0)]  # each basis's peak
    late = peaks_s > plan.times_s[first] + 0.05
    assert late.any()
    moved_paper = np.abs(paper.w_end[:, late]).max()
    moved_free = np.abs(free.w_end[:, late]).max()
    assert moved_free < 0.1 * moved_paper, (moved_free, moved_paper)  # measured 0.036


def test_learned_on_the_table_it_strikes_as_demonstrated(strike) -> None:
    """Learned to e_c (pre-contact 1 mm) on the table: the paper's TP strikes at 0.88 m/s, the
    opt-in's at 0.47, the demonstration's 0.48 (measured, the hammer protocol's ablation)."""
    from server.experiments.hammer import PRE_CONTACT_MEAN_ERROR_M, strike_speed_m_s
    from server.experiments.scored import ScoredEngine, window_config_mean
    from server.learning.sim.plant import ImpedancePlant

    scene, plan = strike
    n_pre = pre_contact_steps(plan, table_top_z_m(scene))
    window = LearningConfig(
        mean_error_m=window_config_mean(PRE_CONTACT_MEAN_ERROR_M, n_pre, plan.n_steps)
    )
    speeds = {}
    for flag in (True, False):
        with ScoredEngine(
            ImpedancePlant(scene, scene.gains["low"]),
            learning_params(scene).gains,
            scored_steps=n_pre,
            learn_in_contact=flag,
        ) as sim:
            (result,) = learn(sim, [plan], config=window)
            assert result.converged, result.stop_reason
            speeds[flag] = strike_speed_m_s(sim.history[-1][0])
    assert speeds[True] > 0.75  # m/s: it learned to push down (measured 0.88)
    assert abs(speeds[False] - 0.48) < 0.05  # measured 0.47


def test_the_setting_travels_with_the_learning_params() -> None:
    robot = load_robot("coman_arm")
    assert learning_params(robot).learn_in_contact is True  # the paper's, by default
    free = learning_params(robot, learn_in_contact=False)
    assert free.to_record()["learning_in_contact"] == 0
    assert "learning_in_contact" not in learning_params(robot).to_record()
    assert LearningParams("exact", 1.0, 0.5).learn_in_contact
