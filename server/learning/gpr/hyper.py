"""Kernel hyperparameters by maximum marginal likelihood, shared by all outputs.

All P normalised outputs share one kernel k(c, c') = s^2 exp(-|(c - c') / l|^2 / 2) + n^2 d,
so the log marginal likelihood is the sum over outputs (Rasmussen & Williams eq. 2.30, 5.9):

    log p(Y) = -tr(K^-1 S) / 2 - P log|K| / 2 - n P log(2 pi) / 2,      S = Y Y^T
    d/dtheta = tr((K^-1 S K^-1 - P K^-1) dK/dtheta) / 2

scikit-learn's ``GaussianProcessRegressor`` computes the same sum but forms an (n, n, P)
tensor per evaluation. ``SharedLikelihood`` keeps (n, n) matrices only: S once per fit, the
squared distances per query dimension once per fit, and per evaluation one Cholesky factor,
K^-1 from it (LAPACK potri) and two products. The hyperparameters are optimised with L-BFGS-B
and the posterior is then built by sklearn with ``optimizer=None``
(docs/decisions/gpr-outputs.md). ``kernel_log_marginal_likelihood`` evaluates the same sum
through sklearn's kernel objects, as fits did before: the cross-check of the fast one.
``CompiledSharedLikelihood`` (``gpr/native``) is the same sum in one C++ call, what fits
evaluate where its library loads; ``SharedLikelihood`` is then its reference.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.optimize import OptimizeResult, minimize
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, Kernel, WhiteKernel

from server.learning.gpr import native
from server.learning.gpr.lapack import cholesky_lower, inverse_from_cholesky, releases_gil
from server.learning.validation import FloatArray

#: Bounds in normalised units (inputs and outputs have unit std over the examples). The
#: length scale's lower bound is raised per data set by ``length_scale_floor``.
AMPLITUDE_BOUNDS = (1e-2, 1e2)
LENGTH_SCALE_BOUNDS = (1e-2, 1e2)
#: Length scales are kept above this share of the examples' median nearest-neighbour distance.
NEIGHBOUR_SHARE = 0.5
#: The noise floor keeps K well conditioned when a large database has near-duplicate
#: queries; 1e-6 of the output variance is far below any learning error we care about.
NOISE_BOUNDS = (1e-6, 1e-1)
NOISE_INITIAL = 1e-4
#: The length scale a fit starts from, and keeps while there are too few examples to fit
#: (``state.min_examples_to_fit``): twice the examples' spread, a smooth prior.
# why: learned TPs vary almost affinely with the goal (docs/decisions/gpr-length-scale.md)
DEFAULT_LENGTH_SCALE = 2.0
#: Added to K's diagonal on top of the white kernel, as sklearn's ``alpha`` does.
JITTER = 1e-10


def make_kernel(n_dims: int, length_scale_min: float = LENGTH_SCALE_BOUNDS[0]) -> Kernel:
    """Constant x RBF (one length scale per query dimension) + white noise."""
    return ConstantKernel(1.0, AMPLITUDE_BOUNDS) * RBF(
        np.full(n_dims, DEFAULT_LENGTH_SCALE), (length_scale_min, LENGTH_SCALE_BOUNDS[1])
    ) + WhiteKernel(NOISE_INITIAL, NOISE_BOUNDS)


def length_scale_floor(X: FloatArray) -> float:
    """Smallest length scale worth fitting for normalised queries ``X`` Shape (n >= 2, K).

    Below about half the spacing of the examples, neighbouring examples are uncorrelated and
    the posterior mean is the examples' mean everywhere except on top of them. Maximum
    likelihood can still prefer that "all noise" optimum when the outputs have a few sharp
    features (docs/decisions/gpr-length-scale.md). The floor is NEIGHBOUR_SHARE times the
    median nearest-neighbour distance; it shrinks as the database grows denser.
    """
    d2 = np.sum((X[:, None, :] - X[None, :, :]) ** 2, axis=-1)
    np.fill_diagonal(d2, np.inf)
    floor = NEIGHBOUR_SHARE * float(np.median(np.sqrt(d2.min(axis=1))))
    return float(np.clip(floor, LENGTH_SCALE_BOUNDS[0], 1.0))


@dataclass(frozen=True)
class KernelParams:
    """Fitted hyperparameters in normalised units: s^2, l Shape (K,), n^2."""

    amplitude: float
    length_scales: FloatArray
    noise: float

    @classmethod
    def of(cls, kernel: Kernel) -> KernelParams:
        params = kernel.get_params()
        return cls(
            amplitude=float(params["k1__k1__constant_value"]),
            length_scales=np.atleast_1d(np.asarray(params["k1__k2__length_scale"], dtype=float)),
            noise=float(params["k2__noise_level"]),
        )

    def to_kernel(self) -> Kernel:
        """The sklearn kernel with these values (the inverse of ``of``)."""
        kernel = make_kernel(self.length_scales.size)
        log_values = np.log([self.amplitude, *self.length_scales, self.noise])
        return kernel.clone_with_theta(log_values)


class SharedLikelihood:
    """log p(Y | X, theta) and its gradient in theta (log hyperparameters: log s^2, log l
    Shape (K,), log n^2) for fixed normalised ``X`` Shape (n, K) and ``Y`` Shape (n, P).

    Calling it returns (-inf, zeros) where K is not positive definite. Agrees with
    ``kernel_log_marginal_likelihood`` to rounding (tests/learning/test_generalize.py); 2.7-9.5x
    faster at n = 6-199 (docs/decisions/gpr-outputs.md).
    """

    #: Calls share nothing mutable: a fit may evaluate it from several threads at once.
    thread_safe = True

    def __init__(self, X: FloatArray, Y: FloatArray) -> None:
        n, n_dims = X.shape
        difference = X[:, None, :] - X[None, :, :]
        # (K, n n): the squared distance along each query dimension, fixed during a fit
        self._squared = np.ascontiguousarray(np.moveaxis(difference**2, -1, 0)).reshape(
            n_dims, n * n
        )
        self._S = Y @ Y.T  # (n, n): Y enters log p(Y) only through Y Y^T
        self._n, self._P = Y.shape
        self._constant = 0.5 * self._n * self._P * np.log(2.0 * np.pi)

    def __call__(self, theta: FloatArray) -> tuple[float, FloatArray]:
        n, P = self._n, self._P
        amplitude, noise = np.exp(theta[0]), np.exp(theta[-1])
        inverse_l2 = np.exp(-2.0 * theta[1:-1])
        K_rbf = amplitude * np.exp(-0.5 * (inverse_l2 @ self._squared)).reshape(n, n)
        K = np.array(K_rbf, order="F")  # LAPACK's layout: factored and inverted in place
        K.flat[:: n + 1] += noise + JITTER
        # LAPACK potrf and potri with the GIL released, so that a fit's starts overlap
        L, info = cholesky_lower(K, overwrite=True)
        if info != 0:
            return -np.inf, np.zeros_like(theta)
        half_log_det = float(np.sum(np.log(np.diag(L))))  # before potri overwrites L
        K_inv, info = inverse_from_cholesky(L, overwrite=True)
        if info != 0:
            return -np.inf, np.zeros_like(theta)
        # potri fills the lower triangle and leaves L's zero upper one: add the
        # transpose and halve the doubled diagonal (both exact in floating point)
        K_inv += K_inv.T
        K_inv.flat[:: n + 1] *= 0.5
        K_inv_S = K_inv @ self._S
        lml = -0.5 * float(np.trace(K_inv_S)) - P * half_log_det - self._constant
        inner = K_inv_S @ K_inv - P * K_inv
        # dK/dlog s^2 = K_rbf, dK/dlog l_k = K_rbf (c_k - c'_k)^2 / l_k^2, dK/dlog n^2 = n^2 I
        weighted = (inner * K_rbf).reshape(-1)
        gradient = np.empty_like(theta, dtype=float)
        gradient[0] = 0.5 * float(weighted.sum())
        gradient[1:-1] = 0.5 * (self._squared @ weighted) * inverse_l2
        gradient[-1] = 0.5 * noise * float(np.trace(inner))
        return lml, gradient


def shared_log_marginal_likelihood(
    theta: FloatArray, X: FloatArray, Y: FloatArray
) -> tuple[float, FloatArray]:
    """log p(Y | X, theta) and its gradient, once (a fit builds one ``SharedLikelihood``)."""
    return SharedLikelihood(X, Y)(theta)


def kernel_log_marginal_likelihood(
    kernel: Kernel, theta: FloatArray, X: FloatArray, Y: FloatArray
) -> tuple[float, FloatArray]:
    """log p(Y | X, theta) and its gradient in theta, through sklearn's kernel objects.

    The reference ``SharedLikelihood`` is tested against (and what fits evaluated before it).

    ``X`` Shape (n, K), ``Y`` Shape (n, P), both normalised. -inf if K is not positive definite.
    ``kernel`` is a working copy whose theta is overwritten (cheaper than cloning per call).
    """
    kernel.theta = theta
    K, K_gradient = kernel(X, eval_gradient=True)
    n, P = Y.shape
    K[np.diag_indices_from(K)] += JITTER
    try:
        L = cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return -np.inf, np.zeros_like(theta)
    # Two triangular solves: scipy's cho_solve is ~30x slower than this for small n here.
    L_inv = solve_triangular(L, np.eye(n), lower=True, check_finite=False)
    A = L_inv.T @ (L_inv @ Y)
    lml = (
        -0.5 * float(np.sum(Y * A))
        - P * float(np.sum(np.log(np.diag(L))))
        - 0.5 * n * P * np.log(2.0 * np.pi)
    )
    inner = A @ A.T - P * (L_inv.T @ L_inv)
    gradient = 0.5 * np.tensordot(inner, K_gradient, axes=([0, 1], [0, 1]))
    return lml, gradient


class KernelObjectLikelihood:
    """``SharedLikelihood``'s interface over ``kernel_log_marginal_likelihood``: how fits
    evaluated the likelihood before it (``bench/expand200.py``'s "before" run)."""

    #: Each call overwrites the working kernel's theta: one thread at a time.
    thread_safe = False

    def __init__(self, X: FloatArray, Y: FloatArray) -> None:
        self._X, self._Y = X, Y
        self._work = make_kernel(X.shape[1])

    def __call__(self, theta: FloatArray) -> tuple[float, FloatArray]:
        return kernel_log_marginal_likelihood(self._work, theta, self._X, self._Y)


class CompiledSharedLikelihood(native.CompiledLikelihood):
    """``SharedLikelihood`` compiled (``gpr/native/likelihood.cc``), with this module's
    JITTER: what fits evaluate where the library loads. One C++ call per evaluation, the
    GIL released for all of it."""

    def __init__(self, X: FloatArray, Y: FloatArray) -> None:
        super().__init__(X, Y, jitter=JITTER)


Likelihood = type[SharedLikelihood] | type[KernelObjectLikelihood] | type[CompiledSharedLikelihood]
#: What ``fit_hyperparameters`` evaluates, a class built once per fit from (X, Y); None:
#: ``CompiledSharedLikelihood`` where its library loads, else ``SharedLikelihood``.
LIKELIHOOD: Likelihood | None = None
#: Threads a fit's starts run on: one per core this process may use. ``SharedLikelihood``
#: releases the GIL in LAPACK (``gpr.lapack``) and BLAS, so the starts overlap.
FIT_THREADS = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
#: Below this many examples an evaluation is too short for threads to gain: measured here
#: (4 starts, 2 cores), ``SharedLikelihood`` 0.9x at n = 6-50, 1.3x at n = 100, 1.5x at
#: n = 150; the compiled one 0.7-0.94x at n = 8-48 (1.18x once at 32), 1.3-1.5x at 56-64,
#: 1.7x at 100, 1.8x at 199.
PARALLEL_MIN_EXAMPLES = 64


def likelihood_type() -> Likelihood:
    """The class a fit evaluates now: LIKELIHOOD, or where it is None the compiled one if
    its library loads (CMPDB_NATIVE not 0), else ``SharedLikelihood``."""
    if LIKELIHOOD is not None:
        return LIKELIHOOD
    return CompiledSharedLikelihood if native.core() is not None else SharedLikelihood


_pools: dict[int, ThreadPoolExecutor] = {}
_pools_lock = threading.Lock()
# a forked child has none of the parent's threads: its fits start pools of their own
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_pools.clear)


def _start_pool(threads: int) -> ThreadPoolExecutor:
    # only descents run on it, and they never submit to it: no task waits on another
    with _pools_lock:
        if threads not in _pools:
            _pools[threads] = ThreadPoolExecutor(threads, thread_name_prefix="cmpdb-gpr-fit")
        return _pools[threads]


def fit_hyperparameters(
    X: FloatArray,
    Y: FloatArray,
    *,
    n_restarts: int,
    rng: np.random.Generator,
    starts: Sequence[FloatArray] | None = None,
) -> tuple[Kernel, float]:
    """Maximise the shared log marginal likelihood from the default start + ``n_restarts``
    log-uniform random starts. Returns the fitted kernel and its log marginal likelihood.
    Length scales are bounded below by ``length_scale_floor(X)``. ``starts`` (log
    hyperparameters, clipped to the bounds) replaces the default and random starts."""
    kernel = make_kernel(X.shape[1], length_scale_floor(X))
    bounds = kernel.bounds
    kind = likelihood_type()
    likelihood = kind(X, Y)

    def objective(theta: FloatArray) -> tuple[float, FloatArray]:
        lml, gradient = likelihood(theta)
        if not np.isfinite(lml):
            return 1e300, np.zeros_like(theta)
        return -lml, -gradient

    if starts is None:
        random = [rng.uniform(bounds[:, 0], bounds[:, 1]) for _ in range(n_restarts)]
        starts = [kernel.theta, *random]

    def descend(start: FloatArray) -> OptimizeResult:
        theta0 = np.clip(start, bounds[:, 0], bounds[:, 1])
        return minimize(objective, theta0, jac=True, method="L-BFGS-B", bounds=bounds)

    # Each start is an independent, deterministic descent: run side by side or one after the
    # other, they give the same results, and the best is chosen in the starts' order.
    threads = min(FIT_THREADS, len(starts))
    if not (kind.thread_safe and releases_gil()) or X.shape[0] < PARALLEL_MIN_EXAMPLES:
        threads = 1
    if threads > 1:
        results = list(_start_pool(threads).map(descend, starts))
    else:
        results = [descend(start) for start in starts]
    best_theta, best_value = kernel.theta, np.inf
    for result in results:
        if np.isfinite(result.fun) and result.fun < best_value:
            best_theta, best_value = np.clip(result.x, bounds[:, 0], bounds[:, 1]), result.fun
    return kernel.clone_with_theta(best_theta), -float(best_value)
