"""What a full GPR fit chooses and an incremental update keeps: normalisation and kernel.

Inputs are normalised by their mean and std over the examples, outputs likewise. Outputs that
are equal in all examples (a shared start y0, zero weights, ...) are copied, not regressed.
A query dimension the examples never vary along (its std below ``CONSTANT_RELATIVE`` of its
size: equal, or equal to round-off) is not regressed: queries are projected onto the
examples' value along it, and the model gives a query off that value the prior's std
(``GprModel``; docs/decisions/gpr-outputs.md). Hyperparameters are fitted on at most
``hyper_subset`` examples (a seeded random subset: the optimisation is O(n^3) per step).

An update keeps all of it (``FitState``), so the updated model is the one a fit with that
state gives; ``n_fitted`` is the example count it was chosen at, which decides when the
background refit of ``cache.py`` is due.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from server.learning.errors import InvalidInputError
from server.learning.gpr.hyper import KernelParams, fit_hyperparameters, make_kernel
from server.learning.gpr.threads import single_threaded_blas
from server.learning.validation import FloatArray

#: An output is constant when its range over the examples is below this share of its size:
#: round-off differences (~1e-15) must not become unit-variance noise after normalisation.
#: A query dimension likewise, by its std: one that varies by round-off only is not a
#: direction the examples explored.
CONSTANT_RELATIVE = 1e-9
#: Up to this many examples the default method is exact eq. 16; above, local GPR.
# why: exact costs O(n^2) per query, p99 4.9 ms at 3,000; local ~1 ms at any size
# (docs/decisions/local-gpr.md)
EXACT_MAX_EXAMPLES = 2000

Method = Literal["auto", "exact", "local"]
METHODS = ("auto", "exact", "local")


def min_examples_to_fit(n_dims: int) -> int:
    """Fewest examples whose hyperparameters are fitted rather than left at the defaults.

    With few examples the mean-removed outputs look anti-correlated (two examples are exactly
    +-1 after normalisation), so maximum likelihood picks length scales far below the example
    spacing: std ~ prior everywhere, useless for interpolation and for active selection
    (docs/decisions/gpr-length-scale.md). Below 2 K + 2 the defaults hold: s^2 = 1,
    l = ``DEFAULT_LENGTH_SCALE`` (twice the examples' spread), noise 1e-4.
    """
    return 2 * n_dims + 2


@dataclass(frozen=True)
class FitOptions:
    """How a fit chooses its state; kept by a model so that its refits choose alike."""

    n_restarts: int = 3
    seed: int = 0
    hyper_subset: int = 256
    method: Method = "auto"

    def __post_init__(self) -> None:
        if int(self.n_restarts) != self.n_restarts or self.n_restarts < 0:
            raise InvalidInputError(
                "n_restarts", f"must be an integer >= 0, got {self.n_restarts!r}"
            )
        if int(self.hyper_subset) != self.hyper_subset or self.hyper_subset < 2:
            raise InvalidInputError(
                "hyper_subset", f"must be an integer >= 2, got {self.hyper_subset!r}"
            )
        if self.method not in METHODS:
            raise InvalidInputError("method", f"must be one of {METHODS}, got {self.method!r}")

    def method_for(self, n: int) -> Literal["exact", "local"]:
        if self.method != "auto":
            return self.method
        return "exact" if n <= EXACT_MAX_EXAMPLES else "local"


@dataclass(frozen=True)
class FitState:
    """Normalisation Shapes (K,) and (P,) (``varying``: the regressed outputs; ``x_varying``:
    the query dimensions the examples vary along) and kernel (None while there is nothing to
    regress) chosen at ``n_fitted`` examples."""

    x_mean: FloatArray
    x_scale: FloatArray
    y_mean: FloatArray
    y_scale: FloatArray
    varying: FloatArray
    params: KernelParams | None
    n_fitted: int
    x_varying: FloatArray

    def normalise_inputs(self, C: FloatArray) -> FloatArray:
        """``C`` Shape (n, K) normalised; 0 along a dimension the examples never vary along."""
        return np.where(self.x_varying, (C - self.x_mean) / self.x_scale, 0.0)

    def off_examples(self, C: FloatArray) -> FloatArray:
        """Whether each query of ``C`` Shape (n, K) lies off the examples' value along a
        dimension they never vary along. Shape (n,), bool."""
        fixed = np.logical_not(self.x_varying)
        tolerance = CONSTANT_RELATIVE * np.maximum(1.0, np.abs(self.x_mean[fixed]))
        return np.any(np.abs(C[:, fixed] - self.x_mean[fixed]) > tolerance, axis=1)

    def normalise_outputs(self, Y: FloatArray) -> FloatArray:
        """The regressed columns of ``Y`` Shape (n, P), normalised -> (n, P_var)."""
        v = self.varying
        return (Y[:, v] - self.y_mean[v]) / self.y_scale[v]

    def fits_constants(self, Y: FloatArray) -> bool:
        """Whether every output copied here is the same in ``Y`` Shape (n, P) too."""
        fixed = np.logical_not(self.varying)
        y_const = self.y_mean[fixed]
        size = np.maximum(1.0, np.maximum(np.abs(y_const), np.abs(Y[:, fixed]).max(axis=0)))
        return bool(np.all(np.abs(Y[:, fixed] - y_const) <= CONSTANT_RELATIVE * size))

    @classmethod
    def choose(cls, C: FloatArray, Y: FloatArray, options: FitOptions) -> FitState:
        """Normalise ``C`` Shape (n, K) and ``Y`` (n, P) and fit the kernel to them."""
        n, n_dims = C.shape
        x_mean = C.mean(axis=0)
        x_std = C.std(axis=0)
        x_varying = x_std > CONSTANT_RELATIVE * np.maximum(1.0, np.abs(C).max(axis=0))
        x_scale = np.where(x_varying, x_std, 1.0)
        y_range = np.ptp(Y, axis=0)
        varying = y_range > CONSTANT_RELATIVE * np.maximum(1.0, np.abs(Y).max(axis=0))
        y_mean = np.where(varying, Y.mean(axis=0), Y[0])
        y_scale = np.where(varying, Y.std(axis=0), 0.0)
        params = None
        if n >= 2 and np.any(varying):
            X_norm = np.where(x_varying, (C - x_mean) / x_scale, 0.0)
            Y_norm = (Y[:, varying] - y_mean[varying]) / y_scale[varying]
            rng = np.random.default_rng(options.seed)
            subset = np.arange(n)
            if subset.size > options.hyper_subset:
                subset = np.sort(rng.choice(n, size=int(options.hyper_subset), replace=False))
            if n >= min_examples_to_fit(n_dims):
                with single_threaded_blas():
                    kernel, _ = fit_hyperparameters(
                        X_norm[subset], Y_norm[subset], n_restarts=options.n_restarts, rng=rng
                    )
            else:
                kernel = make_kernel(n_dims)
            params = KernelParams.of(kernel)
        for array in (x_mean, x_scale, y_mean, y_scale, varying, x_varying):
            array.setflags(write=False)
        return cls(x_mean, x_scale, y_mean, y_scale, varying, params, n, x_varying)
