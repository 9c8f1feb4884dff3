"""GPR over a CMP database (eq. 15-16): query c -> [w_q, w_tau, g, y0, log tau] with a std.

Choices (the paper is silent on them):

* One Gaussian process for all outputs, sharing one kernel (see ``hyper.py``). The posterior
  std in normalised units is then the same for every output; in original units it is that
  std times each output's spread over the examples. ``std_scalar`` is the normalised std of
  the latent function (white noise excluded): ~0 at a training query, -> s far away (s^2 the
  fitted amplitude, 1 for the defaults).
* Inputs are normalised by their mean and std over the examples, outputs likewise. Outputs
  that are equal in all examples (a shared start y0, zero weights, ...) are copied, not
  regressed, and have std 0. A query dimension that never varies keeps scale 1.
* One example: the prediction is that example, std 0 (one example says nothing about the
  spread); ``std_scalar`` is 0 at its query and the prior 1.0 anywhere else.
* Fewer than 2 K + 2 examples keep default hyperparameters (``min_examples_to_fit``).
* Above ``hyper_subset`` examples the hyperparameters are fitted on a seeded random subset
  (the optimisation is O(n^3) per step); the posterior always uses every example.
* ``predict`` evaluates the posterior itself from sklearn's stored Cholesky factor L_ and
  alpha_ (checked against ``GaussianProcessRegressor.predict`` in the tests): it skips
  sklearn's per-call validation and kernel-object overhead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import solve_triangular
from sklearn.gaussian_process import GaussianProcessRegressor

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.hyper import JITTER, KernelParams, fit_hyperparameters, make_kernel
from server.learning.gpr.layout import CmpStd, OutputLayout
from server.learning.gpr.space import QUERY_SPACE_KEY, QuerySpace, query_matrix
from server.learning.gpr.threads import single_threaded_blas
from server.learning.validation import FloatArray

#: An output is constant when its range over the examples is below this share of its size:
#: round-off differences (~1e-15) must not become unit-variance noise after normalisation.
CONSTANT_RELATIVE = 1e-9
#: ``std_scalar`` away from the only example: the normalised prior std.
PRIOR_STD = 1.0


def min_examples_to_fit(n_dims: int) -> int:
    """Fewest examples whose hyperparameters are fitted rather than left at the defaults.

    With few examples the mean-removed outputs look anti-correlated (two examples are exactly
    +-1 after normalisation), so maximum likelihood picks length scales far below the example
    spacing: std ~ prior everywhere, useless for interpolation and for active selection.
    Measured on the 2-D synthetic family: degenerate fits up to 5 examples, sound from 6.
    Below 2 K + 2 the defaults hold: s^2 = 1, l = ``DEFAULT_LENGTH_SCALE`` (twice the
    examples' spread), noise 1e-4.
    """
    return 2 * n_dims + 2


@dataclass(frozen=True)
class Generalization:
    """A predicted CMP (``c`` = the query) with its predictive std in original units."""

    cmp: Cmp
    std: CmpStd
    std_scalar: float
    n_examples: int

    def to_dict(self) -> dict[str, Any]:
        """``{"dmp", "tp", "std", "std_scalar", "n_examples"}``, JSON-ready."""
        assert self.cmp.tp is not None  # a generalized CMP always has its TP
        return {
            "dmp": self.cmp.dmp.to_dict(),
            "tp": self.cmp.tp.to_dict(),
            "std": self.std.to_dict(),
            "std_scalar": self.std_scalar,
            "n_examples": self.n_examples,
        }


@dataclass(frozen=True)
class _Posterior:
    """Precomputed posterior in normalised units. X Shape (n, K), alpha (n, P_var), L (n, n)."""

    X: FloatArray
    inv_length: FloatArray
    amplitude: float
    alpha: FloatArray
    L: FloatArray
    gp: GaussianProcessRegressor

    def kernel_column(self, z: FloatArray) -> FloatArray:
        """k(X, z) without the white term, for normalised queries z Shape (m, K) -> (n, m)."""
        d = (self.X[:, None, :] - z[None, :, :]) * self.inv_length
        return self.amplitude * np.exp(-0.5 * np.einsum("nmk,nmk->nm", d, d))

    def latent_std(self, k: FloatArray) -> FloatArray:
        v = solve_triangular(self.L, k, lower=True, check_finite=False)
        return np.sqrt(np.maximum(self.amplitude - np.einsum("nm,nm->m", v, v), 0.0))


class GprModel:
    """A fitted generalization model; immutable, safe to share between threads."""

    def __init__(
        self,
        *,
        space: QuerySpace,
        layout: OutputLayout,
        queries: FloatArray,
        x_mean: FloatArray,
        x_scale: FloatArray,
        y_mean: FloatArray,
        y_scale: FloatArray,
        varying: FloatArray,
        posterior: _Posterior | None,
        kernel_params: KernelParams | None,
    ) -> None:
        self.space = space
        self.layout = layout
        self.queries = queries
        self._x_mean, self._x_scale = x_mean, x_scale
        self._y_mean, self._y_scale, self._varying = y_mean, y_scale, varying
        self._posterior = posterior
        self.kernel_params = kernel_params

    @property
    def n_examples(self) -> int:
        return int(self.queries.shape[0])

    @property
    def input_normalisation(self) -> tuple[FloatArray, FloatArray]:
        """Query mean and scale over the examples: z = (c - mean) / scale. Shapes (K,)."""
        return self._x_mean, self._x_scale

    @property
    def output_normalisation(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Output mean (the copied value where constant), scale (0 where constant) and the
        mask of regressed outputs, over ``OutputLayout.vector``. Shapes (P,)."""
        return self._y_mean, self._y_scale, self._varying

    @property
    def gaussian_process(self) -> GaussianProcessRegressor | None:
        """The sklearn posterior over the varying, normalised outputs (None if not needed)."""
        return None if self._posterior is None else self._posterior.gp

    @classmethod
    def fit(
        cls,
        examples: Sequence[Cmp],
        space: QuerySpace,
        *,
        n_restarts: int = 3,
        seed: int = 0,
        hyper_subset: int = 256,
    ) -> GprModel:
        """Fit eq. 16 to learned CMPs of one query space.

        Raises InvalidInputError naming the offending example field (``examples[3].c``...).
        """
        if not isinstance(space, QuerySpace):
            raise InvalidInputError("space", "must be a QuerySpace")
        if isinstance(examples, Cmp) or not isinstance(examples, Sequence):
            raise InvalidInputError("examples", "must be a sequence of Cmp")
        if len(examples) == 0:
            raise InvalidInputError("examples", "empty: nothing to generalize from")
        if int(n_restarts) != n_restarts or n_restarts < 0:
            raise InvalidInputError("n_restarts", f"must be an integer >= 0, got {n_restarts!r}")
        if int(hyper_subset) != hyper_subset or hyper_subset < 2:
            raise InvalidInputError(
                "hyper_subset", f"must be an integer >= 2, got {hyper_subset!r}"
            )
        if not isinstance(examples[0], Cmp):
            raise InvalidInputError("examples[0]", "must be a Cmp")
        layout = OutputLayout.of(examples[0])
        for i, example in enumerate(examples):
            layout.check(example, f"examples[{i}]")
            if example.c.shape != (space.n_dims,):
                raise InvalidInputError(
                    f"examples[{i}].c",
                    f"has {example.c.size} dimensions, query space {space.name!r} has "
                    f"{space.n_dims} {space.dims}",
                )
            space.check_recorded(example.metadata, f"examples[{i}].metadata.{QUERY_SPACE_KEY}")
        C = np.stack([example.c for example in examples])
        Y = np.stack([layout.vector(example) for example in examples])

        x_mean = C.mean(axis=0)
        x_std = C.std(axis=0)
        x_scale = np.where(x_std > 0.0, x_std, 1.0)
        y_range = np.ptp(Y, axis=0)
        varying = y_range > CONSTANT_RELATIVE * np.maximum(1.0, np.abs(Y).max(axis=0))
        y_mean = np.where(varying, Y.mean(axis=0), Y[0])
        y_scale = np.where(varying, Y.std(axis=0), 0.0)

        posterior, params = None, None
        if len(examples) >= 2 and np.any(varying):
            X_norm = (C - x_mean) / x_scale
            Y_norm = (Y[:, varying] - y_mean[varying]) / y_scale[varying]
            rng = np.random.default_rng(seed)
            subset = np.arange(len(examples))
            if subset.size > hyper_subset:
                subset = np.sort(rng.choice(subset.size, size=int(hyper_subset), replace=False))
            with single_threaded_blas():
                if len(examples) >= min_examples_to_fit(space.n_dims):
                    kernel, _ = fit_hyperparameters(
                        X_norm[subset], Y_norm[subset], n_restarts=int(n_restarts), rng=rng
                    )
                else:
                    kernel = make_kernel(space.n_dims)
                gp = GaussianProcessRegressor(kernel=kernel, optimizer=None, alpha=JITTER)
                gp.fit(X_norm, Y_norm)
            params = KernelParams.of(gp.kernel_)
            posterior = _Posterior(
                X=X_norm,
                inv_length=1.0 / params.length_scales,
                amplitude=params.amplitude,
                alpha=np.asarray(gp.alpha_),
                L=np.asarray(gp.L_),
                gp=gp,
            )
        for array in (C, x_mean, x_scale, y_mean, y_scale, varying):
            array.setflags(write=False)
        return cls(
            space=space,
            layout=layout,
            queries=C,
            x_mean=x_mean,
            x_scale=x_scale,
            y_mean=y_mean,
            y_scale=y_scale,
            varying=varying,
            posterior=posterior,
            kernel_params=params,
        )

    def _normalise(self, queries: FloatArray) -> FloatArray:
        return (queries - self._x_mean) / self._x_scale

    def std_scalar_at(self, queries: ArrayLike) -> FloatArray:
        """``std_scalar`` for many queries at once. Shape (m, K) -> (m,)."""
        Q = query_matrix(queries, self.space)
        if self._posterior is None:
            if self.n_examples == 1:
                return np.where(np.all(self.queries[0] == Q, axis=1), 0.0, PRIOR_STD)
            return np.zeros(Q.shape[0])
        posterior = self._posterior
        with single_threaded_blas():
            return posterior.latent_std(posterior.kernel_column(self._normalise(Q)))

    def predict(self, query: ArrayLike) -> Generalization:
        """The generalized CMP at ``query`` Shape (K,) and its predictive std."""
        c = self.space.validate_query(query, "query")
        y = self._y_mean.copy()
        if self._posterior is None:
            sigma = float(self.std_scalar_at(c[None])[0])
            y_std = np.zeros_like(y)
        else:
            posterior = self._posterior
            with single_threaded_blas():
                k = posterior.kernel_column(self._normalise(c)[None])  # Shape (n, 1)
                y[self._varying] += self._y_scale[self._varying] * (k[:, 0] @ posterior.alpha)
                sigma = float(posterior.latent_std(k)[0])
            y_std = sigma * self._y_scale
        metadata = {
            "provenance": "generalized",
            QUERY_SPACE_KEY: self.space.to_dict(),
            "n_examples": self.n_examples,
        }
        cmp = self.layout.to_cmp(y, c, metadata)
        return Generalization(
            cmp=cmp,
            std=self.layout.to_std(y_std, y),
            std_scalar=sigma,
            n_examples=self.n_examples,
        )
