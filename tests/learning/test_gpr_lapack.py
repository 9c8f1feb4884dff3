"""The GIL-free LAPACK calls of a GPR fit, and fits whose starts run on threads.

``gpr.lapack`` must give what scipy's f2py wrappers give, bit for bit, so that a fit finds the
same hyperparameters it found before and an expand job makes the same executions
(``bench/expand200``). Running a fit's starts side by side must not change its result either.
"""

from __future__ import annotations

import ctypes
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from scipy.linalg.lapack import dpotrf, dpotri

from server.learning.gpr import hyper, lapack
from server.learning.gpr.lapack import cholesky_lower, inverse_from_cholesky


def _rbf_matrix(n: int, seed: int) -> np.ndarray:
    """A kernel matrix as a fit builds one: exactly symmetric, noise on the diagonal."""
    X = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 3))
    K = np.exp(-0.5 * np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1) / 0.3)
    K.flat[:: n + 1] += 1e-4
    return K


@pytest.mark.parametrize("n", [1, 2, 7, 64, 199])
def test_factor_and_inverse_are_bit_identical_to_scipys_wrappers(n: int) -> None:
    K = _rbf_matrix(n, seed=n)
    L_scipy, info_scipy = dpotrf(K, lower=1, clean=1)
    K_inv_scipy, info_inv_scipy = dpotri(L_scipy, lower=1)
    L, info = cholesky_lower(K)
    K_inv, info_inv = inverse_from_cholesky(L)
    assert (info, info_inv) == (info_scipy, info_inv_scipy) == (0, 0)
    assert np.array_equal(L, L_scipy)
    assert np.array_equal(K_inv, K_inv_scipy)
    # the same layout too: the products a likelihood evaluation makes with it then match
    assert L.flags.f_contiguous and K_inv.flags.f_contiguous
    full_inverse = K_inv + np.tril(K_inv, -1).T
    assert np.allclose(full_inverse @ K, np.eye(n), atol=1e-6)


def test_in_place_gives_the_same_and_copies_only_what_it_must() -> None:
    K = _rbf_matrix(40, seed=4)
    L_copy, _ = cholesky_lower(K)
    K_fortran = np.asfortranarray(K)
    L, _ = cholesky_lower(K_fortran, overwrite=True)
    assert L is K_fortran and np.array_equal(L, L_copy)
    K_inv_copy, _ = inverse_from_cholesky(L_copy)
    K_inv, _ = inverse_from_cholesky(L, overwrite=True)
    assert K_inv is L and np.array_equal(K_inv, K_inv_copy)
    # a C-ordered matrix cannot be handed to LAPACK as it is: it is copied, left as it was
    K_c = K.copy()
    L_c, _ = cholesky_lower(K_c, overwrite=True)
    assert L_c is not K_c and np.array_equal(K_c, K) and np.array_equal(L_c, L_copy)


def test_without_the_c_pointers_the_wrappers_give_the_same_and_fits_stay_serial(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    K = _rbf_matrix(80, seed=5)
    L_c, _ = cholesky_lower(K)
    K_inv_c, _ = inverse_from_cholesky(L_c)
    assert lapack.releases_gil()
    monkeypatch.setattr(lapack, "_routine", lambda name: None)  # a scipy without them
    assert not lapack.releases_gil()
    L, info = cholesky_lower(K)
    K_inv, info_inv = inverse_from_cholesky(L)
    assert (info, info_inv) == (0, 0)
    assert np.array_equal(L, L_c) and np.array_equal(K_inv, K_inv_c)
    used: list[int] = []
    monkeypatch.setattr(hyper, "FIT_THREADS", 2)
    monkeypatch.setattr(hyper, "_start_pool", lambda threads: used.append(threads))
    X, Y = _fit_data(hyper.PARALLEL_MIN_EXAMPLES + 1)
    hyper.fit_hyperparameters(X, Y, n_restarts=1, rng=np.random.default_rng(0))
    assert used == []


def test_a_matrix_that_is_not_positive_definite_reports_the_failing_order() -> None:
    K = np.array([[1.0, 2.0, 0.0], [2.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    _, info_scipy = dpotrf(K, lower=1, clean=1)
    _, info = cholesky_lower(K)
    assert info == info_scipy == 2


def test_the_factor_and_the_inverse_leave_the_gil_free(monkeypatch: pytest.MonkeyPatch) -> None:
    """ctypes releases the GIL for a call through a CFUNCTYPE prototype and keeps it through a
    PYFUNCTYPE one (the ctypes docs): both routines must be the first kind, and the two calls
    must go through them, not scipy's wrappers, which hold it.

    How free the GIL stays is measured, not asserted here: two timed versions of this test
    failed when other tests ran beside them (a ``make test`` and a fresh-clone ``.ci/run``).
    ``python -m bench gpr_gil`` counts the main thread's turns beside each: 5.3-6.3 MHz beside
    ours and 0.10-0.11 MHz beside scipy's potri on an idle host here.
    """
    # the flag that PYFUNCTYPE adds to CFUNCTYPE's: "hold the GIL"
    holds_gil = ctypes.PYFUNCTYPE(None)._flags_ & ~ctypes.CFUNCTYPE(None)._flags_
    assert holds_gil != 0
    assert not lapack._SIGNATURE._flags_ & holds_gil
    for name in ("dpotrf", "dpotri"):
        assert isinstance(lapack._routine(name), lapack._SIGNATURE), name
    calls: list[str] = []

    def held(name: str) -> Callable[..., object]:
        def refuse(*args: object, **kwargs: object) -> object:
            calls.append(name)
            raise AssertionError(f"scipy's {name} wrapper, which holds the GIL, was called")

        return refuse

    for name in ("dpotrf", "dpotri"):
        monkeypatch.setattr(lapack.f2py_lapack, name, held(name))
    L, info = cholesky_lower(_rbf_matrix(50, seed=3))
    K_inv, info_inv = inverse_from_cholesky(L)
    assert (info, info_inv) == (0, 0) and calls == []
    assert np.all(np.isfinite(K_inv))


def _fit_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1.0, 1.0, (n, 2))
    Y = np.sin(X @ rng.normal(size=(2, 30)) * 2.0) + 0.01 * rng.normal(size=(n, 30))
    return X, (Y - Y.mean(axis=0)) / Y.std(axis=0)


@pytest.mark.parametrize("n", [10, hyper.PARALLEL_MIN_EXAMPLES + 16])
def test_starts_on_threads_give_the_serial_fit_exactly(
    n: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    X, Y = _fit_data(n)
    results = {}
    for threads in (1, 2):
        monkeypatch.setattr(hyper, "FIT_THREADS", threads)
        kernel, value = hyper.fit_hyperparameters(X, Y, n_restarts=3, rng=np.random.default_rng(7))
        results[threads] = (kernel.theta, value)
    assert np.array_equal(results[1][0], results[2][0])
    assert results[1][1] == results[2][1]


def test_starts_run_on_the_pool_only_where_it_gains(monkeypatch: pytest.MonkeyPatch) -> None:
    used: list[int] = []
    pool_of = hyper._start_pool

    def recording(threads: int) -> ThreadPoolExecutor:
        used.append(threads)
        return pool_of(threads)

    monkeypatch.setattr(hyper, "FIT_THREADS", 2)
    monkeypatch.setattr(hyper, "_start_pool", recording)
    for n in (hyper.PARALLEL_MIN_EXAMPLES - 1, hyper.PARALLEL_MIN_EXAMPLES):
        X, Y = _fit_data(n)
        hyper.fit_hyperparameters(X, Y, n_restarts=3, rng=np.random.default_rng(1))
    assert used == [2]
    # the kernel-object likelihood mutates a shared kernel: its starts stay on one thread
    monkeypatch.setattr(hyper, "LIKELIHOOD", hyper.KernelObjectLikelihood)
    hyper.fit_hyperparameters(X, Y, n_restarts=3, rng=np.random.default_rng(1))
    assert used == [2]


@pytest.mark.skipif(not hasattr(os, "fork"), reason="fork is POSIX only")
def test_a_forked_child_fits_on_threads_of_its_own(monkeypatch: pytest.MonkeyPatch) -> None:
    """A pool made before a fork has no threads in the child: reusing it would hang there."""
    monkeypatch.setattr(hyper, "FIT_THREADS", 2)
    X, Y = _fit_data(hyper.PARALLEL_MIN_EXAMPLES)
    _, value = hyper.fit_hyperparameters(X, Y, n_restarts=3, rng=np.random.default_rng(2))
    read, write = os.pipe()
    child = os.fork()
    if child == 0:  # pragma: no cover - the child reports through the pipe
        try:
            _, child_value = hyper.fit_hyperparameters(
                X, Y, n_restarts=3, rng=np.random.default_rng(2)
            )
            os.write(write, repr(child_value).encode())
        finally:
            os._exit(0)
    os.close(write)
    deadline = time.monotonic() + 60.0
    while (waited := os.waitpid(child, os.WNOHANG))[0] == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    if waited[0] == 0:
        os.kill(child, 9)
        os.waitpid(child, 0)
        pytest.fail("the forked child's fit did not finish in 60 s: a pool without threads")
    status = waited[1]
    with os.fdopen(read) as pipe:
        assert float(pipe.read()) == value
    assert os.waitstatus_to_exitcode(status) == 0
