"""GPR over a CMP database (eq. 15-16): query c -> [w_q, w_tau, g, y0, log tau] with a std.

In the paper's notation, the database and the map it is regressed into are

    H = {w_tau_k, c_k},   k = 1, ..., n                                         (15)
    F_H : c -> [w_q, w_tau]                                                      (16)

(the paper counts the n examples with M, the number of joints here), and F_H(c) is the
GPR posterior at c. Here each example's output y_k holds w_q, w_tau and the rest of its CMP
(g, y0, log tau; ``layout.py``), normalised per output to zero mean and unit std over the
examples (an output equal in all of them is copied, not regressed), and c_k is normalised
likewise (``state.py``). With Y Shape (n, P) the normalised outputs,
k(c, c') = s^2 exp(-|(c - c') / l|^2 / 2) on normalised queries, K = [k(c_i, c_j)] and
k_* = [k(c_i, c)] Shape (n,), the model computes

    mean(c) = k_*^T (K + sigma_n^2 I)^-1 Y
    var(c)  = k(c, c) - k_*^T (K + sigma_n^2 I)^-1 k_*,      k(c, c) = s^2

with a Cholesky factor L L^T = K + sigma_n^2 I (+ ``hyper.JITTER``): v = L^-1 k_*,
mean = v^T L^-1 Y, var = s^2 - v^T v clipped at 0 (``exact.py``). s^2, l and sigma_n^2 maximise
the marginal likelihood summed over the outputs (``hyper.py``). The prediction is
y_mean + y_scale mean(c) in each output's units, its std y_scale sqrt(var(c)), and
``std_scalar`` = sqrt(var(c)), the latent std (sigma_n^2 not added).

Choices (the paper is silent on them):

* One Gaussian process for all outputs, sharing one kernel (see ``hyper.py``). The posterior
  std in normalised units is then the same for every output; in original units it is that
  std times each output's spread over the examples. ``std_scalar`` is the normalised std of
  the latent function (white noise excluded): ~0 at a training query, -> s far away (s^2 the
  fitted amplitude, 1 for the defaults).
* Normalisation, constant outputs and hyperparameters: ``state.py``. Fewer than 2 K + 2
  examples keep default hyperparameters (``min_examples_to_fit``).
* One example: the prediction is that example, std 0 (one example says nothing about the
  spread); ``std_scalar`` is 0 at its query and the prior 1.0 anywhere else.
* A query dimension the examples never vary along (all at one payload, say) is treated the
  same way: the query is projected onto their value along it for the mean, and var(c) is the
  prior's s^2 where the query lies off that value (variance ratio 1 there): nothing says how
  the outputs change along it. Before, such a dimension kept its raw unit as its scale, and
  the kernel's length scale of 2 claimed a correlation over 2 kg or 2 s that no example
  measured; one that varied by round-off (1e-17) was scaled by that spread instead.
* The posterior is exact eq. 16 up to ``EXACT_MAX_EXAMPLES`` examples and local GPR on each
  query's nearest examples above (``posterior.py``); ``method`` forces either.
* ``updated`` adds and removes examples without refitting: it keeps the normalisation and the
  hyperparameters (``FitState``) and equals ``fit(..., state=model.state)`` on the same
  examples. ``refitted`` chooses them anew (what ``GprCache`` runs in the background).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from sklearn.gaussian_process import GaussianProcessRegressor

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.exact import ExactPosterior
from server.learning.gpr.hyper import JITTER, NOISE_INITIAL, KernelParams
from server.learning.gpr.layout import CmpStd, OutputLayout
from server.learning.gpr.local import LocalPosterior
from server.learning.gpr.posterior import Posterior
from server.learning.gpr.rows import Rows
from server.learning.gpr.space import QUERY_SPACE_KEY, QuerySpace, query_matrix
from server.learning.gpr.state import FitOptions, FitState, Method, min_examples_to_fit
from server.learning.gpr.threads import single_threaded_blas
from server.learning.validation import FloatArray

#: ``std_scalar`` away from the only example: the normalised prior std.
PRIOR_STD = 1.0

__all__ = ["PRIOR_STD", "Generalization", "GprModel", "min_examples_to_fit"]


@dataclass(frozen=True)
class Generalization:
    """A predicted CMP (``c`` = the query) with its predictive std in original units.

    ``variance_ratio`` = (sigma^2 + sigma_n^2) / (s^2 + sigma_n^2), sigma = ``std_scalar``:
    the predictive variance of the outputs (the TP weights among them) at the query over
    their prior variance, noise included in both. It is the share of the prior's uncertainty
    left after the examples: 1 far from them, 1-2 x sigma_n^2 / (s^2 + sigma_n^2) at one of
    their queries (the latent variance there is below sigma_n^2). The output normalisation
    cancels in the ratio, so it holds for every weight.
    """

    cmp: Cmp
    std: CmpStd
    std_scalar: float
    n_examples: int
    variance_ratio: float = 1.0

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


class GprModel:
    """A fitted generalization model; immutable, safe to share between threads.

    ``queries`` Shape (n, K) and ``outputs`` (n, P) are the examples' c and output vectors
    (``OutputLayout.vector``), in row order: ``updated`` removes rows by index and appends.
    """

    def __init__(
        self,
        *,
        space: QuerySpace,
        layout: OutputLayout,
        queries: Rows,
        outputs: Rows,
        state: FitState,
        options: FitOptions,
        posterior: Posterior | None,
    ) -> None:
        self.space, self.layout = space, layout
        self._queries, self._outputs = queries, outputs
        self.state, self.options = state, options
        self._posterior = posterior

    @property
    def queries(self) -> FloatArray:
        return self._queries.array

    @property
    def outputs(self) -> FloatArray:
        return self._outputs.array

    @property
    def n_examples(self) -> int:
        return int(self.queries.shape[0])

    @property
    def kernel_params(self) -> KernelParams | None:
        return self.state.params

    @property
    def method(self) -> str:
        """``exact``, ``local``, or ``none`` when nothing is regressed."""
        posterior = self._posterior
        if posterior is None:
            return "none"
        return "exact" if isinstance(posterior, ExactPosterior) else "local"

    @property
    def nbytes(self) -> int:
        """Memory held by the examples and the posterior [bytes]."""
        posterior = 0 if self._posterior is None else self._posterior.nbytes
        return int(self.queries.nbytes + self.outputs.nbytes + posterior)

    @property
    def input_normalisation(self) -> tuple[FloatArray, FloatArray]:
        """Query mean and scale over the examples: z = (c - mean) / scale. Shapes (K,)."""
        return self.state.x_mean, self.state.x_scale

    @property
    def output_normalisation(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Output mean (the copied value where constant), scale (0 where constant) and the
        mask of regressed outputs, over ``OutputLayout.vector``. Shapes (P,)."""
        return self.state.y_mean, self.state.y_scale, self.state.varying

    @property
    def gaussian_process(self) -> GaussianProcessRegressor | None:
        """sklearn's posterior over the same normalised examples and kernel, fitted on each
        call (an independent check of this one; None when nothing is regressed)."""
        params = self.state.params
        if self._posterior is None or params is None:
            return None
        gp = GaussianProcessRegressor(kernel=params.to_kernel(), optimizer=None, alpha=JITTER)
        return gp.fit(self._posterior.X, self.state.normalise_outputs(self.outputs))

    @classmethod
    def fit(
        cls,
        examples: Sequence[Cmp],
        space: QuerySpace,
        *,
        n_restarts: int = 3,
        seed: int = 0,
        hyper_subset: int = 256,
        method: Method = "auto",
        state: FitState | None = None,
    ) -> GprModel:
        """Fit eq. 16 to learned CMPs of one query space; with ``state``, keep its
        normalisation and hyperparameters (what ``updated`` gives on the same examples).

        Raises InvalidInputError naming the offending example field (``examples[3].c``...).
        """
        if not isinstance(space, QuerySpace):
            raise InvalidInputError("space", "must be a QuerySpace")
        if isinstance(examples, Cmp) or not isinstance(examples, Sequence):
            raise InvalidInputError("examples", "must be a sequence of Cmp")
        if len(examples) == 0:
            raise InvalidInputError("examples", "empty: nothing to generalize from")
        options = FitOptions(n_restarts, seed, hyper_subset, method)
        if not isinstance(examples[0], Cmp):
            raise InvalidInputError("examples[0]", "must be a Cmp")
        layout = OutputLayout.of(examples[0])
        C, Y = _arrays(examples, space, layout)
        if state is None:
            state = FitState.choose(C, Y, options)
        elif state.y_mean.shape != (layout.n_outputs,) or state.x_mean.shape != (space.n_dims,):
            raise InvalidInputError("state", "is for other outputs or another query space")
        elif not state.fits_constants(Y):
            raise InvalidInputError("state", "an output it copies varies in these examples")
        elif np.any(state.off_examples(C)):
            raise InvalidInputError(
                "state", "a query dimension it holds constant varies in these examples"
            )
        return cls._build(space, layout, C, Y, state, options)

    @classmethod
    def _build(
        cls,
        space: QuerySpace,
        layout: OutputLayout,
        C: FloatArray,
        Y: FloatArray,
        state: FitState,
        options: FitOptions,
    ) -> GprModel:
        posterior: Posterior | None = None
        if C.shape[0] >= 2 and state.params is not None:
            X, Y_norm = state.normalise_inputs(C), state.normalise_outputs(Y)
            with single_threaded_blas():
                if options.method_for(C.shape[0]) == "exact":
                    posterior = ExactPosterior.fit(X, Y_norm, state.params)
                else:
                    posterior = LocalPosterior.fit(X, Y_norm, state.params)
        return cls(
            space=space,
            layout=layout,
            queries=Rows(C),
            outputs=Rows(Y),
            state=state,
            options=options,
            posterior=posterior,
        )

    def refitted(self) -> GprModel:
        """The same examples with normalisation and hyperparameters chosen anew."""
        state = FitState.choose(self.queries, self.outputs, self.options)
        return self._build(self.space, self.layout, self.queries, self.outputs, state, self.options)

    def updated(self, *, added: Sequence[Cmp] = (), removed: Sequence[int] = ()) -> GprModel | None:
        """The examples without rows ``removed``, then ``added`` appended, under this state.

        None when that needs a refit: an output copied so far varies in ``added``, or a query
        dimension held constant so far (``FitState.x_varying``) does, nothing would be
        regressed, no example would be left, or the factor update broke down.
        Raises InvalidInputError naming ``examples[i]`` (the i-th of ``added``) for an
        example unlike the others.
        """
        C_new, Y_new = _arrays(added, self.space, self.layout) if added else (None, None)
        return self.updated_rows(C_new, Y_new, removed)

    def updated_rows(
        self, C_new: FloatArray | None, Y_new: FloatArray | None, removed: Sequence[int] = ()
    ) -> GprModel | None:
        """``updated`` on output vectors: ``C_new`` Shape (b, K), ``Y_new`` (b, P)."""
        removed = sorted({int(i) for i in removed})
        if removed and not 0 <= removed[0] <= removed[-1] < self.n_examples:
            raise InvalidInputError("removed", f"indices must lie in [0, {self.n_examples})")
        n_left = self.n_examples - len(removed) + (0 if C_new is None else C_new.shape[0])
        if self._posterior is None or n_left < 2 or self.state.params is None:
            return None
        if Y_new is not None and not self.state.fits_constants(Y_new):
            return None
        if C_new is not None and np.any(self.state.off_examples(C_new)):
            return None  # a query dimension held constant so far varies: refit
        queries, outputs = self._queries.without(removed), self._outputs.without(removed)
        if C_new is not None and Y_new is not None:
            queries, outputs = queries.appended(C_new), outputs.appended(Y_new)
        method = self.options.method_for(n_left)
        if method != self.method:  # crossed EXACT_MAX_EXAMPLES: same state, other posterior
            return self._build(
                self.space, self.layout, queries.array, outputs.array, self.state, self.options
            )
        try:
            with single_threaded_blas():
                posterior = self._posterior.without(removed) if removed else self._posterior
                if C_new is not None and Y_new is not None:
                    X_new = self.state.normalise_inputs(C_new)
                    posterior = posterior.appended(X_new, self.state.normalise_outputs(Y_new))
        except np.linalg.LinAlgError:  # a Schur complement lost to round-off: refit instead
            return None
        return GprModel(
            space=self.space,
            layout=self.layout,
            queries=queries,
            outputs=outputs,
            state=self.state,
            options=self.options,
            posterior=posterior,
        )

    def _normalise(self, queries: FloatArray) -> FloatArray:
        return self.state.normalise_inputs(queries)

    def std_scalar_at(self, queries: ArrayLike) -> FloatArray:
        """``std_scalar`` for many queries at once. Shape (m, K) -> (m,)."""
        Q = query_matrix(queries, self.space)
        if self._posterior is None:
            if self.n_examples == 1:
                return np.where(np.all(self.queries[0] == Q, axis=1), 0.0, PRIOR_STD)
            return np.zeros(Q.shape[0])
        with single_threaded_blas():
            return self._with_unexplored(Q, self._posterior.latent_std(self._normalise(Q)))

    def _with_unexplored(self, Q: FloatArray, std: FloatArray) -> FloatArray:
        """``std`` Shape (m,) of the projected queries ``Q`` (m, K), or the prior's s where a
        query lies off the examples along a dimension they never vary along: the examples say
        nothing of how the outputs change along it (as one example says nothing off itself)."""
        params = self.state.params
        s = PRIOR_STD if params is None else float(np.sqrt(params.amplitude))
        return np.where(self.state.off_examples(Q), s, std)

    def predict(self, query: ArrayLike) -> Generalization:
        """The generalized CMP at ``query`` Shape (K,) and its predictive std."""
        c = self.space.validate_query(query, "query")
        y_mean, y_scale, varying = self.output_normalisation
        y = y_mean.copy()
        if self._posterior is None:
            sigma = float(self.std_scalar_at(c[None])[0])
            y_std = np.zeros_like(y)
        else:
            with single_threaded_blas():
                mean_norm, sigma = self._posterior.mean_and_std(self._normalise(c))
            sigma = float(self._with_unexplored(c[None], np.array([sigma]))[0])
            y[varying] += y_scale[varying] * mean_norm
            y_std = sigma * y_scale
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
            variance_ratio=self.variance_ratio(sigma),
        )

    def variance_ratio(self, std_scalar: float) -> float:
        """``Generalization.variance_ratio`` for a latent std ``std_scalar``, in (0, 1].

        Without fitted hyperparameters (one example, or no output varies) the default
        kernel's s^2 = PRIOR_STD^2 and sigma_n^2 = NOISE_INITIAL stand in."""
        params = self.state.params
        s2, noise = PRIOR_STD**2, NOISE_INITIAL
        if params is not None:
            s2, noise = params.amplitude, params.noise
        return float(min(1.0, (std_scalar**2 + noise) / (s2 + noise)))


def _arrays(
    examples: Sequence[Cmp], space: QuerySpace, layout: OutputLayout
) -> tuple[FloatArray, FloatArray]:
    """Checked queries Shape (n, K) and output vectors (n, P) of ``examples``."""
    for i, example in enumerate(examples):
        layout.check(example, f"examples[{i}]")
        if example.c.shape != (space.n_dims,):
            raise InvalidInputError(
                f"examples[{i}].c",
                f"has {example.c.size} dimensions, query space {space.name!r} has "
                f"{space.n_dims} {space.dims}",
            )
        space.check_recorded(example.metadata, f"examples[{i}].metadata.{QUERY_SPACE_KEY}")
    C = np.stack([example.c for example in examples]).astype(float)
    Y = np.stack([layout.vector(example) for example in examples])
    return C, Y
