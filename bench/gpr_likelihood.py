"""One evaluation of a GPR fit's likelihood: compiled (``gpr/native``) against numpy's.

A fit evaluates the shared log marginal likelihood and its gradient about 30 times per start,
4 starts per fit (``hyper.fit_hyperparameters``); ``bench/expand200``'s job does 24,600 of
them at n = 6-199 examples, P = 184 outputs. Here both ``SharedLikelihood`` (numpy) and
``CompiledSharedLikelihood`` evaluate the same (X, Y, theta) at each N of SIZES, one BLAS
thread, ours and numpy's interleaved; each figure is the best of ROUNDS x CALLS calls.

Keys, per n in SIZES: ``gpr_likelihood_ms_numpy_<n>``, ``gpr_likelihood_ms_compiled_<n>``
and ``gpr_likelihood_speedup_<n>`` (numpy's time over the compiled one's); and
``gpr_likelihood_compiled`` (1 where the library loaded; 0 and no other key without it).
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from server.learning.gpr import hyper, native

SIZES = (6, 50, 100, 199)
#: bench/expand200's output count (the TP and DMP weights that vary over its queries).
OUTPUTS = 184
ROUNDS = 5
CALLS = 50


def _mean_ms(
    call: hyper.SharedLikelihood | hyper.CompiledSharedLikelihood, theta: np.ndarray
) -> float:
    started = time.perf_counter()
    for _ in range(CALLS):
        call(theta)
    return (time.perf_counter() - started) / CALLS * 1e3


def run() -> dict[str, float]:
    if native.core() is None:
        return {"gpr_likelihood_compiled": 0.0}
    rng = np.random.default_rng(0)
    figures = {"gpr_likelihood_compiled": 1.0}
    with threadpool_limits(1, user_api="blas"):
        for n in SIZES:
            X = rng.uniform(-1.7, 1.7, (n, 2))
            Y = np.sin(X @ rng.normal(size=(2, OUTPUTS)) + rng.uniform(0, 6, OUTPUTS))
            Y = (Y - Y.mean(axis=0)) / Y.std(axis=0)
            numpy_one = hyper.SharedLikelihood(X, Y)
            compiled = hyper.CompiledSharedLikelihood(X, Y)
            theta = hyper.make_kernel(2).theta  # a fit's default start
            numpy_ms, compiled_ms = [], []
            for _ in range(ROUNDS):
                numpy_ms.append(_mean_ms(numpy_one, theta))
                compiled_ms.append(_mean_ms(compiled, theta))
            figures[f"gpr_likelihood_ms_numpy_{n}"] = min(numpy_ms)
            figures[f"gpr_likelihood_ms_compiled_{n}"] = min(compiled_ms)
            figures[f"gpr_likelihood_speedup_{n}"] = min(numpy_ms) / min(compiled_ms)
    return figures
