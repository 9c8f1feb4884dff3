"""The warm-start rule: P_0 of eq. 11 scaled by the GPR variance ratio (warm_start.py)."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning.demos import reach_dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.hyper import NOISE_INITIAL
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import GOAL_OFFSET_2D
from server.learning.learner import LearningConfig, learn
from server.learning.rls import LAMBDA, RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from server.learning.warm_start import stationary_p, warm_start_p0
from tests.utils import circle_queries, synthetic_learned_cmp


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


@pytest.fixture(scope="module")
def reach_plan(coman):
    (plan,) = plans_for(coman, [reach_dmp(coman, np.array([0.14, 0.0, 0.0]))])
    return plan


def test_variance_ratio_is_one_far_away_and_the_noise_share_at_an_example() -> None:
    examples = [synthetic_learned_cmp(c) for c in circle_queries(8)]
    model = GprModel.fit(examples, GOAL_OFFSET_2D, seed=0)
    params = model.kernel_params
    assert params is not None
    s2, noise = params.amplitude, params.noise
    at_example = model.predict(examples[0].c).variance_ratio
    inside = model.predict([0.05, 0.03]).variance_ratio
    far = model.predict([5.0, 5.0]).variance_ratio
    # At a stored query only noise is left: the latent variance there is at most
    # s^2 sigma_n^2 / (s^2 + sigma_n^2) < sigma_n^2 (an example alone), so the ratio lies
    # between the noise share and twice it (measured 2.0x: neighbours barely help).
    noise_share = noise / (s2 + noise)
    assert noise_share <= at_example <= 2.0 * noise_share
    assert at_example < 1e-3  # measured 2.6e-7: noise 1e-6 against the fitted s^2 = 7.7
    assert at_example < inside < far
    assert far == pytest.approx(1.0, abs=1e-9)  # 25 m away: the prior, all of it
    # Equal to sklearn's predictive variance (white noise included) over the prior's.
    gp = model.gaussian_process
    assert gp is not None
    x_mean, x_scale = model.input_normalisation
    queries = np.array([examples[0].c, [0.05, 0.03], [0.6, -0.4]])
    _, std = gp.predict((queries - x_mean) / x_scale, return_std=True)
    ours = [model.predict(q).variance_ratio for q in queries]
    np.testing.assert_allclose(ours, std[:, 0] ** 2 / (s2 + noise), rtol=1e-6)


def test_variance_ratio_of_one_example_uses_the_default_kernel() -> None:
    model = GprModel.fit([synthetic_learned_cmp([0.1, 0.0])], GOAL_OFFSET_2D)
    assert model.predict([0.1, 0.0]).variance_ratio == NOISE_INITIAL / (1.0 + NOISE_INITIAL)
    assert model.predict([0.0, 0.1]).variance_ratio == 1.0  # one example says nothing there


def test_stationary_p_is_the_fixed_point_of_repeated_executions(reach_plan) -> None:
    for lam in (0.999, LAMBDA):
        schedule = reach_plan.schedule(lam)
        regression = RecursiveRegression(np.zeros((4, reach_plan.n_basis)), P0=1.0, lam=lam)
        for _ in range(200):  # lambda^L per execution ~ e^-1 (0.999) or e^-5 (0.995)
            regression.shared_iteration_gains(schedule)
        p_inf = stationary_p(schedule)
        active = p_inf > 0.0
        assert active.sum() == reach_plan.n_basis  # every basis is active in a 1 s reach
        np.testing.assert_allclose(regression.P[0, active], p_inf[active], rtol=1e-9)
        assert np.all(p_inf < 0.1)  # measured 0.003-0.007 (0.999), 0.013-0.055 (0.995)


def test_warm_start_p0_scales_p0_by_the_ratio_down_to_the_stationary_floor(reach_plan) -> None:
    config = LearningConfig()
    p_inf = stationary_p(reach_plan.schedule(config.lam))
    cold = warm_start_p0(1.0, config, reach_plan)
    assert np.array_equal(cold, np.full(reach_plan.n_basis, config.p0))  # a cold start's P_0
    half = warm_start_p0(0.5, config, reach_plan)
    np.testing.assert_array_equal(half, np.full(reach_plan.n_basis, 0.5))  # 0.5 > P_inf
    at_example = warm_start_p0(1e-7, config, reach_plan)
    np.testing.assert_array_equal(at_example, p_inf)  # never below what learning reaches
    scaled = warm_start_p0(0.03, LearningConfig(p0=2.0), reach_plan)
    np.testing.assert_array_equal(scaled, np.maximum(0.06, np.minimum(2.0, p_inf)))
    small_p0 = LearningConfig(p0=1e-3)  # a P_0 below P_inf: the floor never raises it
    np.testing.assert_array_equal(warm_start_p0(0.5, small_p0, reach_plan), 1e-3)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(InvalidInputError, match="variance_ratio"):
            warm_start_p0(bad, config, reach_plan)


def test_learn_starts_from_the_given_p0(coman, reach_plan) -> None:
    config = LearningConfig(max_iterations=2)
    M = coman.dof
    with make_engine(coman) as engine:
        (default,) = learn(engine, [reach_plan], config=config)
        (ratio_one,) = learn(
            engine, [reach_plan], config=config, initial_p0=[warm_start_p0(1.0, config, reach_plan)]
        )
        floor = warm_start_p0(0.0, config, reach_plan)
        (certain,) = learn(engine, [reach_plan], config=config, initial_p0=[floor])
    # Ratio 1 is the paper's P_0 exactly: the same weights, bit for bit.
    for a, b in zip(default.trace, ratio_one.trace, strict=True):
        assert a.e_p == b.e_p
    assert np.array_equal(default.tp.w, ratio_one.tp.w)
    # From P_inf (0.003-0.007) the first execution moves the weights far less than from
    # P_0 = 1: measured 1.0 N m against 3.9 N m at most.
    step_default = np.abs(default.trace[1].tp.w - reach_plan.zero_tp(M).w).max()
    step_certain = np.abs(certain.trace[1].tp.w - reach_plan.zero_tp(M).w).max()
    assert step_certain < 0.5 * step_default  # measured 0.26
    with pytest.raises(InvalidInputError, match="initial_p0"), make_engine(coman) as engine:
        learn(engine, [reach_plan], config=config, initial_p0=[1.0, 1.0])
