"""Simulation engines and the learner (eq. 7, 10-14) on the shipped robots."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from server.learning.learner import LearningConfig, learn
from server.learning.protocols.reach import run_reach
from server.learning.protocols.setup import make_engine, plans_for, reach_dmp, reach_offsets_m
from server.learning.robots import load_robot
from server.learning.sim.signal import LearningGains
from tests.utils import iiwa_or_skip


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


@pytest.fixture(scope="module")
def two_plans(coman):
    # Two directions of the reach protocol (0 and 135 degrees).
    offsets = reach_offsets_m(8)[[0, 3]]
    return plans_for(coman, [reach_dmp(coman, offset) for offset in offsets])


@pytest.mark.parametrize("engine", ["batched", "online"])
def test_both_engines_learn_two_reaches_to_1mm(coman, two_plans, engine) -> None:
    with make_engine(coman, engine) as sim:
        results = learn(sim, two_plans, config=LearningConfig(mean_error_m=1e-3))
    for result in results:
        assert result.converged, result.stop_reason
        assert result.final.mean_error_m < 1e-3  # e_c: 1 mm mean
        assert result.trace[0].e_p > result.final.e_p
        assert np.all(np.isfinite(result.tp.w))
        assert result.iterations <= 8
    if engine == "batched":
        # A zero TP under low gains misses by >= 1 cm mean (the `low` preset's purpose).
        assert min(r.trace[0].mean_error_m for r in results) >= 0.01


def test_engines_execute_the_same_motion_without_learning(coman, two_plans) -> None:
    """With K_n = 0 the plants are identical and a fixed TP gives the same trajectory."""
    gains = replace(coman.gains["low"], kn_nms_per_rad=0.0)
    rng = np.random.default_rng(5)
    tp = two_plans[0].zero_tp(coman.dof).with_weights(rng.normal(0.0, 0.5, (coman.dof, 30)))
    records = {}
    for kind in ("batched", "online"):
        with make_engine(coman, kind, gains=gains, learning=LearningGains(1.0, 0.0)) as sim:
            records[kind] = sim.execute(two_plans[:1], [tp])[0]
    gap_m = np.abs(records["batched"].p_m - records["online"].p_m).max()
    assert gap_m < 1e-9  # same MuJoCo steps, same controls
    np.testing.assert_allclose(records["batched"].eps_nm, records["online"].eps_nm, atol=1e-3)


def test_absurd_learning_gains_end_in_a_clean_failure(coman, two_plans) -> None:
    absurd = LearningGains(alpha_t=1e6, beta_t=1e5)
    with make_engine(coman, "batched", learning=absurd) as sim:
        (result,) = learn(sim, two_plans[:1], config=LearningConfig(max_iterations=10))
    assert not result.converged
    assert result.stop_reason.startswith("diverged")
    assert np.all(np.isfinite(result.tp.w))  # the TP kept is the last finite one
    assert len(result.trace) < 10


def test_reach_protocol_on_coman_arm(coman) -> None:
    """Experiment 1 (Fig. 2): the acceptance figures of issue 3."""
    data = run_reach(coman).to_dict()
    iterations = [target["iterations"] for target in data["targets"]]
    assert all(target["converged"] for target in data["targets"])
    assert max(iterations) <= 8
    assert float(np.median(iterations)) <= 5
    for target in data["targets"]:
        assert target["final_mean_error_m"] <= 1e-3  # 1 mm
        assert target["initial_mean_error_m"] >= 10 * target["final_mean_error_m"]
    assert data["kp_ratio"] <= 0.1  # low K_p at most 1/10 of the stiff K_p for that accuracy


def test_iiwa14_learns_a_reach() -> None:
    iiwa = iiwa_or_skip()
    plans = plans_for(iiwa, [reach_dmp(iiwa, reach_offsets_m(8)[2])])
    with make_engine(iiwa, "batched") as sim:
        (result,) = learn(sim, plans)
    assert result.converged, result.stop_reason
    assert result.final.mean_error_m < 1e-3  # 1 mm
    assert result.trace[0].mean_error_m >= 0.01  # the low preset misses by >= 1 cm first


def test_feedback_error_signal_equals_the_jacobian_form(coman, two_plans) -> None:
    """Proportional gains: eps read off the actuator sensors == J^T (alpha_t e + beta_t e_dot)."""
    from server.learning.sim.batched import BatchedEngine
    from server.learning.sim.signal import learning_signal

    low = coman.gains["low"]
    gains = LearningGains(0.8 * low.kp_n_per_m, 0.8 * low.kd_ns_per_m)
    with make_engine(coman, "batched", learning=gains) as sim:
        assert isinstance(sim, BatchedEngine) and sim._feedback_scale == pytest.approx(0.8)
        record = sim.execute(two_plans[:1], [two_plans[0].zero_tp(coman.dof)])[0]
        J = sim._jacobians(record.qpos)
    plan = two_plans[0]
    expected = learning_signal(
        J, plan.p_d_m - record.p_m, plan.p_dot_d_m_s - record.p_dot_m_s, gains
    )
    # J is interpolated between samples 4 ms apart: agreement to 0.1 % of the signal's range.
    assert np.abs(record.eps_nm - expected).max() < 1e-3 * np.abs(expected).max()
