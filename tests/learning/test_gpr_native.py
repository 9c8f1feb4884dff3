"""The compiled GPR likelihood (server/learning/gpr/native) against numpy's SharedLikelihood."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

from server.learning.gpr import hyper, native
from server.learning.gpr.native import CompiledLikelihood, NativeUnavailableError

pytestmark = pytest.mark.skipif(
    native.core(respect_switch=False) is None, reason="no C++ compiler: fits run numpy"
)


def _data(n: int, dims: int, outputs: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.7, 1.7, (n, dims))
    Y = np.sin(X @ rng.normal(size=(dims, outputs)) * 1.5) + 0.01 * rng.normal(size=(n, outputs))
    return X, (Y - Y.mean(axis=0)) / Y.std(axis=0)


@pytest.mark.parametrize(
    ("n", "dims", "outputs"), [(2, 1, 1), (7, 2, 184), (40, 3, 12), (120, 2, 60), (90, 4, 200)]
)
def test_it_agrees_with_numpy_over_the_bounds(n: int, dims: int, outputs: int) -> None:
    X, Y = _data(n, dims, outputs, seed=n)
    numpy_one, compiled = hyper.SharedLikelihood(X, Y), hyper.CompiledSharedLikelihood(X, Y)
    kernel = hyper.make_kernel(dims, hyper.length_scale_floor(X))
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(25):
        theta = rng.uniform(kernel.bounds[:, 0], kernel.bounds[:, 1])
        lml, gradient = numpy_one(theta)
        lml_c, gradient_c = compiled(theta)
        if not np.isfinite(lml):
            assert lml_c == -np.inf and np.array_equal(gradient_c, np.zeros_like(theta))
            continue
        compared += 1
        # rounding, amplified by K's condition number at the noise bound (1e-6)
        assert abs(lml_c - lml) <= 5e-9 * max(1.0, abs(lml))
        assert np.max(np.abs(gradient_c - gradient)) <= 1e-6 * max(1.0, np.max(np.abs(gradient)))
    assert compared >= 20


@pytest.mark.parametrize(("n", "outputs"), [(7, 184), (40, 12), (90, 200), (150, 184)])
def test_from_s_and_from_y_it_is_the_same_likelihood(n: int, outputs: int) -> None:
    # K^-1 S K^-1 from S = Y Y^T (4 n^3 flops) or from A = K^-1 Y (3 n^2 P): the fewer is
    # taken (4 n < 3 P), and either agrees with numpy's to rounding
    X, Y = _data(n, 2, outputs, seed=n + 1)
    by_s = CompiledLikelihood(X, Y, jitter=hyper.JITTER, by_gram=True)
    by_y = CompiledLikelihood(X, Y, jitter=hyper.JITTER, by_gram=False)
    assert CompiledLikelihood(X, Y, jitter=hyper.JITTER).by_gram == (4 * n < 3 * outputs)
    numpy_one = hyper.SharedLikelihood(X, Y)
    kernel = hyper.make_kernel(2, hyper.length_scale_floor(X))
    rng = np.random.default_rng(2)
    compared = differing = 0
    for _ in range(20):
        theta = rng.uniform(kernel.bounds[:, 0], kernel.bounds[:, 1])
        (lml_s, grad_s), (lml_y, grad_y) = by_s(theta), by_y(theta)
        lml, gradient = numpy_one(theta)
        if not np.isfinite(lml):
            assert lml_s == lml_y == -np.inf
            continue
        compared += 1
        differing += lml_s != lml_y or not np.array_equal(grad_s, grad_y)
        for value, grad in ((lml_s, grad_s), (lml_y, grad_y)):
            assert abs(value - lml) <= 5e-9 * max(1.0, abs(lml))
            assert np.max(np.abs(grad - gradient)) <= 1e-6 * max(1.0, np.max(np.abs(gradient)))
    assert compared >= 15
    # two sums in another order: they differ in rounding, so S did reach the C++ (measured:
    # every finite evaluation of every case differs in the last bits)
    assert differing >= 0.8 * compared


def test_where_k_is_not_positive_definite_it_answers_as_numpy_does() -> None:
    X = np.zeros((5, 2))  # five equal queries: K = s^2 11^T + (n^2 + jitter) I
    Y = np.arange(10.0).reshape(5, 2)
    theta = np.array([np.log(1e30), 0.0, 0.0, np.log(1e-30)])
    lml, gradient = hyper.SharedLikelihood(X, Y)(theta)
    lml_c, gradient_c = hyper.CompiledSharedLikelihood(X, Y)(theta)
    assert lml == lml_c == -np.inf
    assert np.array_equal(gradient, gradient_c) and not np.any(gradient_c)


def test_a_fit_with_it_finds_numpys_optimum(monkeypatch: pytest.MonkeyPatch) -> None:
    X, Y = _data(70, 2, 40, seed=3)
    fitted = {}
    for kind in (hyper.SharedLikelihood, hyper.CompiledSharedLikelihood):
        monkeypatch.setattr(hyper, "LIKELIHOOD", kind)
        kernel, value = hyper.fit_hyperparameters(X, Y, n_restarts=3, rng=np.random.default_rng(4))
        fitted[kind] = (kernel.theta, value)
    (theta, value), (theta_c, value_c) = fitted.values()
    assert abs(value_c - value) <= 1e-9 * abs(value)
    assert np.max(np.abs(theta_c - theta)) <= 1e-4  # log units: L-BFGS-B's own tolerance


def test_fits_evaluate_it_by_default_and_numpy_when_asked(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(hyper, "LIKELIHOOD", None)
    monkeypatch.delenv("CMPDB_NATIVE", raising=False)
    assert hyper.likelihood_type() is hyper.CompiledSharedLikelihood
    monkeypatch.setenv("CMPDB_NATIVE", "0")
    assert hyper.likelihood_type() is hyper.SharedLikelihood
    monkeypatch.delenv("CMPDB_NATIVE")
    monkeypatch.setattr(native, "core", lambda **_: None)  # no compiler, a failed build
    assert hyper.likelihood_type() is hyper.SharedLikelihood
    monkeypatch.setattr(hyper, "LIKELIHOOD", hyper.KernelObjectLikelihood)
    assert hyper.likelihood_type() is hyper.KernelObjectLikelihood


def test_without_the_library_it_says_why(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(native, "core", lambda **_: None)
    with pytest.raises(NativeUnavailableError):
        CompiledLikelihood(np.zeros((2, 1)), np.ones((2, 1)), jitter=1e-10)


def test_a_scipy_without_c_pointers_leaves_the_library_unloaded(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(native.cython_blas, "__pyx_capi__", {})
    with pytest.raises(NativeUnavailableError, match="dsymm"):
        native.load()


def test_each_call_leaves_the_gil_free() -> None:
    """A CDLL function: ctypes releases the GIL for its calls (PyDLL's keep it), so a fit's
    starts overlap on threads. How much they gain is measured in ``hyper``'s comments."""
    lib = native.core(respect_switch=False)
    assert lib is not None and not isinstance(lib, ctypes.PyDLL)
    holds_gil = ctypes.PYFUNCTYPE(None)._flags_ & ~ctypes.CFUNCTYPE(None)._flags_
    assert holds_gil != 0 and not lib.cmp_gpr_log_likelihood._flags_ & holds_gil
