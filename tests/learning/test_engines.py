"""The exact engine (eq. 7 + per-step eq. 10-13) and the learner (eq. 14) on both robots."""

from __future__ import annotations

import numpy as np
import pytest

from server.experiments.reach import reach_offsets_m
from server.learning.basis import PSI_FLOOR
from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig, learn
from server.learning.learning_signal import LearningGains
from server.learning.params import learning_gains
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from tests.utils import hand_written_loop, iiwa_or_skip


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


@pytest.fixture(scope="module")
def two_plans(coman):
    # Two directions of the reach protocol (0 and 135 degrees).
    offsets = reach_offsets_m(8)[[0, 3]]
    return plans_for(coman, [reach_dmp(coman, offset) for offset in offsets])


def test_engine_is_eq7_and_eq10_13_step_by_step(coman, two_plans) -> None:
    """Both backends against a loop written out in the test, over one learning execution
    from a nonzero TP: same path to 1e-9 m, same end weights to 1e-9 N m."""
    plan = two_plans[1]
    gains = learning_gains(coman)
    w0 = np.random.default_rng(0).normal(0.0, 0.5, (coman.dof, plan.n_basis))
    expected_p, expected_w, _ = hand_written_loop(coman, plan, gains, w0, lam=0.995, p0=1.0)
    for backend in ("exact", "reference"):
        with make_engine(coman, backend) as engine:
            regression = RecursiveRegression(w0, P0=1.0, lam=0.995)
            (record,) = engine.run([plan], [regression], [True])
        assert np.abs(record.p_m - expected_p).max() < 1e-9, backend  # m
        assert np.abs(regression.w - expected_w).max() < 1e-9, backend  # N m
        assert np.abs(record.w_end - expected_w).max() < 1e-9
    assert np.abs(expected_w - w0).max() > 0.1  # N m: the weights did move during it


def test_backends_agree_on_a_batch(coman, two_plans) -> None:
    """mujoco.batch (its J from the joint axes) against plain MuJoCo, two movements at once,
    one learning and one fixed."""
    records = {}
    for backend in ("exact", "reference"):
        with make_engine(coman, backend) as engine:
            regressions = [RecursiveRegression(np.zeros((coman.dof, 30))) for _ in two_plans]
            records[backend] = engine.run(two_plans, regressions, [True, False])
    for a, b in zip(records["exact"], records["reference"], strict=True):
        assert np.abs(a.p_m - b.p_m).max() < 1e-9  # m
        assert np.abs(a.tau_total_nm - b.tau_total_nm).max() < 1e-6  # N m
    assert np.array_equal(records["exact"][1].w_end, np.zeros((coman.dof, 30)))  # fixed TP


def test_learner_meets_e_c_and_stores_the_tp_that_met_it(coman, two_plans) -> None:
    """The stored TP is the one whose fixed-weight execution met e_c: replayed on either
    backend it gives the same e_p (within 5 %) and stays under e_c."""
    config = LearningConfig(mean_error_m=1e-3)
    with make_engine(coman) as engine:
        results = learn(engine, two_plans, config=config)
    for plan, result in zip(two_plans, results, strict=True):
        assert result.converged, result.stop_reason
        assert not result.final.learned and result.final.met
        assert result.trace[0].e_p > 5 * result.final.e_p  # zero TP misses by far more
        assert result.executions <= 8
        for backend in ("exact", "reference"):
            with make_engine(coman, backend) as engine:
                (replay,) = engine.execute([plan], [result.tp])
            assert abs(replay.e_p - result.final.e_p) <= 0.05 * result.final.e_p
            assert replay.e_p < result.e_c


def test_a_generalized_start_that_meets_e_c_is_stored_without_learning(coman, two_plans):
    config = LearningConfig(mean_error_m=1e-3)
    with make_engine(coman) as engine:
        (learned,) = learn(engine, two_plans[:1], config=config)
        (again,) = learn(engine, two_plans[:1], [learned.tp], config, check_first=True)
    assert again.converged and again.iterations == 0 and again.executions == 1
    np.testing.assert_array_equal(again.tp.w, learned.tp.w)


def test_absurd_learning_gains_end_in_a_clean_failure(coman, two_plans) -> None:
    absurd = LearningGains(alpha_t=5e6, beta_t=5e5)
    with make_engine(coman, learning=absurd) as engine:
        results = learn(engine, two_plans, config=LearningConfig(max_iterations=6))
    for result in results:
        assert not result.converged
        assert result.stop_reason.startswith("diverged"), result.stop_reason
        assert np.all(np.isfinite(result.tp.w))
        assert all(log.is_finite() or not log.learned for log in result.trace[:-1])


def test_motors_saturate_the_total_command(coman, two_plans) -> None:
    """A TP far beyond the motors: the applied torque is clipped to +-tau_max per joint."""
    plan = two_plans[0]
    with make_engine(coman) as engine:
        huge = plan.zero_tp(coman.dof).with_weights(np.full((coman.dof, 30), 500.0))
        (record,) = engine.execute([plan], [huge])
    peak = np.abs(record.tau_total_nm).max(axis=0)
    np.testing.assert_allclose(peak, coman.torque_limit_nm, rtol=1e-12)


def test_plans_of_different_lengths_run_in_one_call(coman) -> None:
    plans = plans_for(coman, [reach_dmp(coman, [0.1, 0, 0], d) for d in (0.5, 1.0)])
    with make_engine(coman) as engine:
        records = engine.execute(plans, [p.zero_tp(coman.dof) for p in plans])
        (alone,) = engine.execute(plans[1:], [plans[1].zero_tp(coman.dof)])
    assert [r.p_m.shape[0] for r in records] == [500, 1000]
    assert np.abs(records[1].p_m - alone.p_m).max() < 1e-12


def test_iiwa_learns_a_reach_to_1mm() -> None:
    robot = iiwa_or_skip()
    plans = plans_for(robot, [reach_dmp(robot, reach_offsets_m(8)[2])])
    with make_engine(robot) as engine:
        (result,) = learn(engine, plans, config=LearningConfig(mean_error_m=1e-3))
    assert result.converged, result.stop_reason
    assert result.final.mean_error_m < 1e-3  # m
    assert result.executions <= 5  # measured: 3 (2 learning + the check)


def test_psi_floor_is_what_the_engine_skips(coman, two_plans) -> None:
    """At a step where a basis is below PSI_FLOOR it gets no update (eq. 11 skipped there),
    and everywhere else it does."""
    plan = two_plans[0]
    below = plan.psi < PSI_FLOOR  # (L, N): most bases are far from most steps
    assert 0.3 < below.mean() < 0.9  # measured 0.69 on this 1 s plan
    regression = RecursiveRegression(np.zeros((coman.dof, 30)))
    gains = regression.shared_iteration_gains(plan.schedule(regression.lam))
    assert np.all(gains[below] == 0.0)
    assert np.all(gains[~below] > 0.0)


def test_checking_from_above_e_c_stores_what_the_paper_rule_stores(coman, two_plans) -> None:
    """check_below = 1.5 (the default) against the paper's rule (1.0): both store a TP that
    meets e_c with its weights fixed, the default in no more executions."""
    results = {}
    for check_below in (1.0, 1.5):
        with make_engine(coman) as engine:
            config = LearningConfig(mean_error_m=1e-3, check_below=check_below)
            results[check_below] = learn(engine, two_plans, config=config)
    for paper, default in zip(results[1.0], results[1.5], strict=True):
        assert paper.converged and default.converged
        assert default.executions <= paper.executions
        for result in (paper, default):
            assert not result.final.learned and result.final.e_p < result.e_c


def test_out_of_executions_says_what_the_last_one_showed(coman) -> None:
    """A budget spent on a learning execution that met e_c: the reason said "e_p >= e_c"
    (with the last mean error 0.89 mm against e_c's 1 mm); it now says no check was left."""
    (plan,) = plans_for(coman, [reach_dmp(coman, np.array([0.1, 0.05, 0.0]))])
    with make_engine(coman) as engine:
        (short,) = learn(engine, [plan], config=LearningConfig(max_iterations=2))
    last = short.trace[-1]
    assert not short.converged and last.learned and last.e_p < short.e_c  # met while learning
    assert "none left to check its TP" in short.stop_reason
    assert short.tp is last.tp  # the TP that ran: its e_p is the one known
    with make_engine(coman) as engine:
        (one,) = learn(engine, [plan], config=LearningConfig(max_iterations=1))
    assert one.trace[-1].e_p > one.e_c and one.stop_reason.startswith("stopped: e_p >= e_c")


def test_a_resume_that_checks_first_redoes_the_check_bit_for_bit(coman) -> None:
    """How jobs resume (server.jobs.execute, rounds): from the last persisted TP with
    check_first. Killed while the check of a learned TP ran, the resumed job runs that same
    check, so it ends as the uninterrupted run did (e_p identical, one execution)."""
    (plan,) = plans_for(coman, [reach_dmp(coman, np.array([0.1, -0.1, 0.0]))])
    with make_engine(coman) as engine:
        (straight,) = learn(engine, [plan])
    assert straight.converged and not straight.final.learned
    persisted = straight.trace[-2].tp_next  # what the last learning execution left
    with make_engine(coman) as engine:
        (resumed,) = learn(engine, [plan], [persisted], check_first=True)
    assert resumed.converged and resumed.executions == 1
    assert resumed.final.e_p == straight.final.e_p
    assert np.array_equal(resumed.tp.w, straight.tp.w)


@pytest.mark.parametrize(
    ("field", "value"),
    [("max_iterations", 2.5), ("max_iterations", True), ("growth_patience", 0)],
)
def test_counts_are_integers_named_when_wrong(field: str, value) -> None:
    """2.5 executions was accepted and failed later with a TypeError in learn()."""
    from server.learning.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match=field):
        LearningConfig(**{field: value})
