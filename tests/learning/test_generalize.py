"""GPR generalization (eq. 15-16): exactness, interpolation, std, validation, normalisation."""

from __future__ import annotations

import dataclasses
import json
import threading
import time

import numpy as np
import pytest

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.generalize import (
    GOAL_DURATION_PAYLOAD,
    GOAL_OFFSET_2D,
    GOAL_OFFSET_3D,
    PRIOR_STD,
    GprCache,
    GprModel,
    QuerySpace,
    space_for,
)
from server.learning.gpr.hyper import (
    DEFAULT_LENGTH_SCALE,
    SharedLikelihood,
    kernel_log_marginal_likelihood,
    length_scale_floor,
    make_kernel,
    shared_log_marginal_likelihood,
)
from server.learning.gpr.model import min_examples_to_fit
from tests.utils import assert_finite, circle_queries, synthetic_learned_cmp


@pytest.fixture(scope="module")
def circle_model() -> tuple[GprModel, list[Cmp]]:
    examples = [synthetic_learned_cmp(c) for c in circle_queries(8)]
    return GprModel.fit(examples, GOAL_OFFSET_2D, seed=0), examples


def test_one_example_is_returned_exactly() -> None:
    example = synthetic_learned_cmp([0.1, -0.05])
    model = GprModel.fit([example], GOAL_OFFSET_2D)
    for query in ([0.1, -0.05], [0.3, 0.2]):
        estimate = model.predict(query)
        assert estimate.n_examples == 1
        assert estimate.cmp.tp is not None and example.tp is not None
        assert np.array_equal(estimate.cmp.dmp.w, example.dmp.w)  # bit-exact copy
        assert np.array_equal(estimate.cmp.dmp.g, example.dmp.g)
        assert np.array_equal(estimate.cmp.dmp.y0, example.dmp.y0)
        assert np.array_equal(estimate.cmp.tp.w, example.tp.w)
        assert estimate.cmp.dmp.tau_s == example.dmp.tau_s
        assert estimate.cmp.tp.tau_s == example.tp.tau_s
        assert np.array_equal(estimate.cmp.c, query)
        assert estimate.cmp.metadata["provenance"] == "generalized"
        assert np.all(estimate.std.dmp_w == 0.0) and np.all(estimate.std.tp_w == 0.0)
    # No spread is known from one example: std_scalar is 0 at it and the prior elsewhere.
    assert model.predict([0.1, -0.05]).std_scalar == 0.0
    assert model.predict([0.3, 0.2]).std_scalar == PRIOR_STD


def test_interior_query_of_a_circle_is_interpolated(circle_model) -> None:
    model, examples = circle_model
    query = np.array([0.05, 0.03])
    estimate, truth = model.predict(query), synthetic_learned_cmp(query)
    assert estimate.cmp.tp is not None and truth.tp is not None
    dmp_spread = np.ptp([e.dmp.w for e in examples], axis=0).max()
    tp_spread = np.ptp([e.tp.w for e in examples if e.tp is not None], axis=0).max()
    dmp_err = np.abs(estimate.cmp.dmp.w - truth.dmp.w)
    tp_err = np.abs(estimate.cmp.tp.w - truth.tp.w)
    # Measured 0.074 and 0.089 of the spread: 8 examples on the rim, none inside.
    assert dmp_err.max() < 0.12 * dmp_spread
    assert tp_err.max() < 0.15 * tp_spread
    g_err_m = np.abs(estimate.cmp.dmp.g - truth.dmp.g).max()
    assert g_err_m < 5e-3  # 5 mm of a 0.4 m wide circle; measured 3.4 mm
    # The std is roughly calibrated but overconfident here, with no example inside the
    # circle: measured 48 % / 74 % / 85 % of the errors within 1 / 2 / 3 sigma.
    within = np.concatenate(
        [(dmp_err <= 3 * estimate.std.dmp_w).ravel(), (tp_err <= 3 * estimate.std.tp_w).ravel()]
    )
    assert within.mean() >= 0.75
    assert_finite(estimate.cmp.dmp.w, estimate.cmp.tp.w, estimate.std.dmp_w, estimate.std.tp_w)


def test_std_is_small_at_examples_and_large_far_away(circle_model) -> None:
    model, examples = circle_model
    at_example = model.predict(examples[0].c).std_scalar
    inside = model.predict([0.05, 0.03]).std_scalar
    far = model.predict([1.0, 1.0]).std_scalar
    assert at_example < 0.01  # measured 1.0e-3: the 1e-6 noise floor
    assert at_example < inside < far
    assert far > 0.5  # measured 2.7 (-> sqrt of the fitted amplitude)
    # Std in original units: shaped like the weights, 0 for outputs all examples share.
    estimate = model.predict([0.05, 0.03])
    assert estimate.std.dmp_w.shape == (3, 30) and estimate.std.tp_w.shape == (4, 30)
    assert np.all(estimate.std.y0 == 0.0) and estimate.std.dmp_tau_s == 0.0
    assert np.all(estimate.std.g[:2] > 0.0) and estimate.std.g[2] == 0.0
    data = json.loads(json.dumps(estimate.to_dict()))  # JSON-ready for the API
    assert np.array_equal(data["std"]["tp"]["w"], estimate.std.tp_w)
    assert Cmp.from_dict({**data, "c": [0.05, 0.03]}).dmp.n_basis == 30


def test_fast_posterior_matches_sklearn_predict(circle_model) -> None:
    model, _ = circle_model
    gp = model.gaussian_process
    assert gp is not None and model.kernel_params is not None
    queries = np.array([[0.05, 0.03], [-0.12, 0.2], [0.6, -0.4]])
    x_mean, x_scale = model.input_normalisation
    y_mean, y_scale, varying = model.output_normalisation
    mean_norm, std_norm = gp.predict((queries - x_mean) / x_scale, return_std=True)
    # sklearn's std includes the white-noise term; ours is the latent function's.
    ours = model.std_scalar_at(queries)
    np.testing.assert_allclose(ours**2 + model.kernel_params.noise, std_norm[:, 0] ** 2, rtol=1e-9)
    for query, sk_mean in zip(queries, mean_norm, strict=True):
        vector = model.layout.vector(model.predict(query).cmp)
        np.testing.assert_allclose(
            vector[varying], y_mean[varying] + y_scale[varying] * sk_mean, rtol=1e-9, atol=1e-9
        )
    assert varying.sum() == 3 * 30 + 4 * 30 + 2  # weights + goal x, y regressed; rest copied


def test_shared_log_marginal_likelihood_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(3)
    X = rng.normal(size=(12, 2))
    Y = np.sin(X @ rng.normal(size=(2, 5)))
    kernel = make_kernel(2)
    theta = np.log([1.5, 0.8, 1.3, 1e-3])
    lml, gradient = shared_log_marginal_likelihood(theta, X, Y)
    step = 1e-6
    numeric = np.empty_like(theta)
    for i in range(theta.size):
        up, down = theta.copy(), theta.copy()
        up[i] += step
        down[i] -= step
        lml_up = shared_log_marginal_likelihood(up, X, Y)[0]
        lml_down = shared_log_marginal_likelihood(down, X, Y)[0]
        numeric[i] = (lml_up - lml_down) / (2 * step)
    np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-6)
    # Same value as sklearn's per-output sum.
    from sklearn.gaussian_process import GaussianProcessRegressor

    gp = GaussianProcessRegressor(kernel.clone_with_theta(theta), optimizer=None, alpha=1e-10)
    gp.fit(X, Y)
    assert abs(gp.log_marginal_likelihood(theta) - lml) < 1e-8 * abs(lml)


@pytest.mark.parametrize("n", [2, 40, 200])
def test_shared_likelihood_agrees_with_sklearn_kernel_objects(n: int) -> None:
    """The (n, n)-only evaluation fits use is the kernel objects' sum to rounding, at the
    default start, at random starts across the bounds (ill-conditioned ones included: noise
    1e-6 with long length scales) and at the bounds' corners; -inf where both find K not PD."""
    rng = np.random.default_rng(n)
    X = rng.uniform(-1.7, 1.7, size=(n, 2))
    Y = np.column_stack([np.sin(X @ rng.normal(size=2)) for _ in range(184)])
    Y = (Y - Y.mean(axis=0)) / np.maximum(Y.std(axis=0), 1e-12)
    kernel = make_kernel(2, length_scale_floor(X) if n > 2 else 1e-2)
    bounds = kernel.bounds
    thetas = [kernel.theta, bounds[:, 0], bounds[:, 1]]
    thetas += [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(8)]
    fast = SharedLikelihood(X, Y)
    work = kernel.clone_with_theta(kernel.theta)
    compared = 0
    for theta in thetas:
        reference, reference_gradient = kernel_log_marginal_likelihood(work, theta, X, Y)
        lml, gradient = fast(theta)
        if not np.isfinite(reference):
            assert lml == -np.inf
            continue
        compared += 1
        # measured: <= 4e-10 relative on the value, <= 1e-9 of the largest gradient entry
        # (the two invert an ill-conditioned K by different routes)
        assert abs(lml - reference) <= 5e-9 * max(1.0, abs(reference))
        scale = max(1.0, float(np.max(np.abs(reference_gradient))))
        assert np.max(np.abs(gradient - reference_gradient)) <= 1e-7 * scale
    assert compared >= 8


def _with(example: Cmp, **changes) -> Cmp:
    return dataclasses.replace(example, **changes)


def test_mixed_query_spaces_and_shapes_are_refused() -> None:
    examples = [synthetic_learned_cmp(c) for c in circle_queries(6)]
    cases = {
        "examples[3].c": [*examples[:3], synthetic_learned_cmp([0.1, 0.0, 1.0])],
        "examples[2].metadata.query_space": [
            *examples[:2],
            _with(examples[2], metadata={"query_space": "goal_duration_payload"}),
        ],
        "examples[1].tp": [examples[0], _with(examples[1], tp=None)],
        "examples[4].tp.w": [
            *examples[:4],
            synthetic_learned_cmp([0.0, 0.1], n_tp_basis=20),
        ],
        "examples[1].dmp.alpha_x": [
            examples[0],
            _with(examples[1], dmp=dataclasses.replace(examples[1].dmp, alpha_x=4.0)),
        ],
        "examples": [],
    }
    for field, bad in cases.items():
        with pytest.raises(InvalidInputError) as caught:
            GprModel.fit(bad, GOAL_OFFSET_2D)
        assert caught.value.field == field
    # The full form of a recorded space must match in dimensions too.
    other_dims = {"query_space": GOAL_OFFSET_3D.to_dict()}
    with pytest.raises(InvalidInputError, match="query space") as caught:
        GprModel.fit([_with(examples[0], metadata=other_dims)], GOAL_OFFSET_2D)
    assert caught.value.field == "examples[0].metadata.query_space"
    same = {"query_space": GOAL_OFFSET_2D.to_dict()}
    assert GprModel.fit([_with(examples[0], metadata=same)], GOAL_OFFSET_2D).n_examples == 1


def test_bad_queries_are_refused(circle_model) -> None:
    model, _ = circle_model
    for bad in ([0.1], [0.1, 0.2, 0.3], [np.nan, 0.0], [0.0, np.inf], "ab"):
        with pytest.raises(InvalidInputError) as caught:
            model.predict(bad)
        assert caught.value.field == "query"
    with pytest.raises(InvalidInputError, match="NaN"):
        model.predict([np.nan, 0.0])
    with pytest.raises(InvalidInputError) as caught:
        model.std_scalar_at([[0.0, 0.0, 0.0]])
    assert caught.value.field == "queries"


def test_constant_outputs_are_copied_and_varying_durations_predicted() -> None:
    rng = np.random.default_rng(5)
    queries = np.column_stack(
        [rng.uniform(-0.2, 0.2, 14), rng.uniform(-0.2, 0.2, 14), rng.uniform(0.8, 1.6, 14)]
    )
    queries = np.column_stack([queries, np.zeros(14)])  # payload never varies
    examples = [synthetic_learned_cmp(c) for c in queries]
    model = GprModel.fit(examples, GOAL_DURATION_PAYLOAD, seed=1)
    query = np.array([0.02, -0.03, 1.2, 0.0])
    estimate, truth = model.predict(query), synthetic_learned_cmp(query)
    assert np.array_equal(estimate.cmp.dmp.y0, examples[0].dmp.y0)  # constant: copied
    assert np.all(estimate.std.y0 == 0.0) and estimate.std.g[2] == 0.0
    assert estimate.std.dmp_tau_s > 0.0  # duration varies, so it is regressed
    tau_err_s = abs(estimate.cmp.dmp.tau_s - truth.dmp.tau_s)
    assert tau_err_s < 0.02  # 20 ms of 0.8-1.6 s from 14 examples; measured 6.8 ms
    assert estimate.cmp.tp is not None
    assert abs(estimate.cmp.tp.tau_s - estimate.cmp.dmp.tau_s) < 1e-9  # equal in every example
    assert_finite(estimate.cmp.dmp.w, estimate.std.dmp_w)


def _at_payload(payloads_kg: list[float]) -> list[Cmp]:
    """Examples at 8 goals of a 14 cm circle, 1 s, at the payloads given (one per goal)."""
    goals = circle_queries(8, 0.14)
    return [
        synthetic_learned_cmp([dx, dy, 1.0, kg])
        for (dx, dy), kg in zip(goals, payloads_kg, strict=True)
    ]


def test_a_dimension_never_varied_gives_the_prior_std_off_the_examples() -> None:
    # All examples at payload 0: they say nothing of how the TP changes with the payload.
    model = GprModel.fit(_at_payload([0.0] * 8), GOAL_DURATION_PAYLOAD, seed=0)
    goal = [0.1293, 0.0536, 1.0]
    on, off = model.predict([*goal, 0.0]), model.predict([*goal, 0.5])
    assert on.variance_ratio < 0.01  # measured 4.3e-4: an interior goal, all examples near
    assert off.variance_ratio == 1.0
    assert model.kernel_params is not None
    assert off.std_scalar == pytest.approx(np.sqrt(model.kernel_params.amplitude), rel=1e-12)
    assert np.all(off.std.tp_w >= on.std.tp_w)
    # The mean keeps what the examples say at their payload (the query projected onto it).
    assert on.cmp.tp is not None and off.cmp.tp is not None
    np.testing.assert_allclose(off.cmp.tp.w, on.cmp.tp.w, rtol=0, atol=1e-12)
    truth_on = synthetic_learned_cmp([*goal, 0.0]).tp
    assert truth_on is not None
    assert np.abs(on.cmp.tp.w - truth_on.w).max() < 0.01  # measured 0.6 mN m


def test_a_dimension_varied_by_round_off_only_is_one_never_varied() -> None:
    exact = GprModel.fit(_at_payload([0.0] * 8), GOAL_DURATION_PAYLOAD, seed=0)
    rounded = GprModel.fit(_at_payload([1e-17] + [0.0] * 7), GOAL_DURATION_PAYLOAD, seed=0)
    for kg in (0.0, 0.5):
        a, b = exact.predict([0.1293, 0.0536, 1.0, kg]), rounded.predict([0.1293, 0.0536, 1.0, kg])
        assert a.cmp.tp is not None and b.cmp.tp is not None
        np.testing.assert_allclose(b.cmp.tp.w, a.cmp.tp.w, rtol=0, atol=1e-9)
        assert b.variance_ratio == pytest.approx(a.variance_ratio, rel=1e-6)


def test_an_example_along_a_dimension_held_constant_needs_a_refit() -> None:
    model = GprModel.fit(_at_payload([0.0] * 8), GOAL_DURATION_PAYLOAD, seed=0)
    heavy = synthetic_learned_cmp([0.05, 0.05, 1.0, 1.0])
    assert model.updated(added=[heavy]) is None
    with pytest.raises(InvalidInputError) as caught:
        GprModel.fit([*_at_payload([0.0] * 8), heavy], GOAL_DURATION_PAYLOAD, state=model.state)
    assert caught.value.field == "state"
    refitted = GprModel.fit([*_at_payload([0.0] * 8), heavy], GOAL_DURATION_PAYLOAD, seed=0)
    assert refitted.predict([0.1293, 0.0536, 1.0, 0.5]).variance_ratio < 1.0


def test_identical_outputs_give_zero_std() -> None:
    example = synthetic_learned_cmp([0.0, 0.0])
    copies = [_with(example, c=np.array(c)) for c in circle_queries(4)]
    model = GprModel.fit(copies, GOAL_OFFSET_2D)
    estimate = model.predict([0.3, 0.1])
    assert estimate.std_scalar == 0.0 and np.all(estimate.std.dmp_w == 0.0)
    assert np.array_equal(estimate.cmp.dmp.w, example.dmp.w)


def test_few_examples_keep_default_hyperparameters() -> None:
    assert min_examples_to_fit(2) == 6
    five = GprModel.fit([synthetic_learned_cmp(c) for c in circle_queries(5)], GOAL_OFFSET_2D)
    six = GprModel.fit([synthetic_learned_cmp(c) for c in circle_queries(6)], GOAL_OFFSET_2D)
    assert five.kernel_params is not None and six.kernel_params is not None
    assert five.kernel_params.amplitude == 1.0
    assert np.all(five.kernel_params.length_scales == DEFAULT_LENGTH_SCALE)
    assert six.kernel_params.amplitude != 1.0  # fitted


def test_hyperparameters_on_a_subset_still_interpolate() -> None:
    rng = np.random.default_rng(11)
    queries = rng.uniform(-0.2, 0.2, size=(40, 2))
    examples = [synthetic_learned_cmp(c, n_dmp_basis=8, n_tp_basis=8) for c in queries]
    model = GprModel.fit(examples, GOAL_OFFSET_2D, hyper_subset=12, n_restarts=1, seed=2)
    query = np.array([0.03, 0.07])
    estimate = model.predict(query)
    truth = synthetic_learned_cmp(query, n_dmp_basis=8, n_tp_basis=8)
    assert estimate.cmp.tp is not None and truth.tp is not None
    tp_err_nm = np.abs(estimate.cmp.tp.w - truth.tp.w).max()
    assert tp_err_nm < 0.01  # 10 mN m of a +-3 N m signal, 40 examples; measured 0.08 mN m


def test_query_space_values() -> None:
    assert GOAL_OFFSET_2D != GOAL_OFFSET_3D  # same name, other dimension: other space
    assert QuerySpace.from_dict(GOAL_DURATION_PAYLOAD.to_dict()) == GOAL_DURATION_PAYLOAD
    for name, dims, field in [
        ("Goal", ("dx_m",), "query_space.name"),
        ("goal", (), "query_space.dims"),
        ("goal", ("dx_m", "dx_m"), "query_space.dims"),
        ("goal", ("dx m",), "query_space.dims"),
    ]:
        with pytest.raises(InvalidInputError) as caught:
            QuerySpace(name, dims)
        assert caught.value.field == field


def test_a_stored_name_and_dimension_give_one_space() -> None:
    """space_for is the one reading of a row's (query_space, query_dim): API and jobs."""
    assert space_for("goal_offset", 2) is GOAL_OFFSET_2D
    assert space_for("goal_offset", 3) is GOAL_OFFSET_3D
    assert space_for("goal_duration_payload", 4) is GOAL_DURATION_PAYLOAD
    assert space_for("goal_offset", 1) == QuerySpace("goal_offset", ("c0",))  # unknown dim
    assert space_for("custom", 2).dims == ("c0", "c1")


class _CountingFit:
    """A fit function that counts its calls (stands in for ``GprModel.fit``)."""

    def __init__(self, delay_s: float = 0.0) -> None:
        self.calls = 0
        self.delay_s = delay_s
        self._lock = threading.Lock()

    def __call__(self, examples, space):
        with self._lock:
            self.calls += 1
        time.sleep(self.delay_s)
        return GprModel.fit(examples, space, n_restarts=0)


def test_cache_refits_only_when_the_key_changes() -> None:
    fit = _CountingFit()
    cache = GprCache(max_entries=2, fit=fit)
    loads: list[str] = []

    def loader(tag: str, n_dims: int = 2):
        def load():
            loads.append(tag)
            queries = np.column_stack([circle_queries(3), np.ones((3, n_dims - 2))])
            return [synthetic_learned_cmp(c, n_dmp_basis=4, n_tp_basis=4) for c in queries]

        return load

    first = cache.get("arm", GOAL_OFFSET_2D, (1, 3), loader("v1"))
    again = cache.get("arm", GOAL_OFFSET_2D, (1, 3), loader("v1-again"))
    assert again is first and fit.calls == 1 and loads == ["v1"]  # hit: no load, no fit
    newer = cache.get("arm", GOAL_OFFSET_2D, (2, 4), loader("v2"))
    assert newer is not first and fit.calls == 2  # version changed: one refit
    cache.get("arm", GOAL_OFFSET_2D, (2, 4), loader("v2-again"))
    assert fit.calls == 2 and cache.hit_count == 2
    cache.get("other_arm", GOAL_OFFSET_2D, (2, 4), loader("other"))
    cache.get("arm", QuerySpace("goal_offset", ("dx_m", "dy_m")), (2, 4), loader("x"))
    assert fit.calls == 3  # an equal QuerySpace value is the same key
    cache.get(
        "arm", GOAL_OFFSET_3D, 0, loader("3d", n_dims=3)
    )  # third key, max_entries=2: evicts LRU
    assert len(cache) == 2 and fit.calls == 4
    cache.get("other_arm", GOAL_OFFSET_2D, (2, 4), loader("other-again"))
    assert fit.calls == 5  # "other_arm" was the least recently used and had been evicted
    cache.invalidate("arm")
    assert len(cache) == 1
    with pytest.raises(InvalidInputError) as caught:
        cache.get("arm", GOAL_OFFSET_2D, [1, 2], loader("unhashable"))
    assert caught.value.field == "version"


def test_cache_fits_once_under_concurrent_requests() -> None:
    fit = _CountingFit(delay_s=0.05)
    cache = GprCache(fit=fit)
    examples = [synthetic_learned_cmp(c, n_dmp_basis=4, n_tp_basis=4) for c in circle_queries(3)]
    models: list[GprModel] = []

    def worker() -> None:
        models.append(cache.get("arm", GOAL_OFFSET_2D, 7, lambda: examples))

    threads = [threading.Thread(target=worker) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert fit.calls == 1  # the seven late threads waited for the first fit
    assert len(models) == 8 and all(model is models[0] for model in models)
