"""The GP posterior over normalised examples: one abstract base, one file per method.

A posterior holds normalised queries X Shape (n, K) and regressed outputs Y Shape (n, P_var)
under fixed hyperparameters, and answers mean and latent std at normalised queries. It is
immutable: ``appended`` and ``without`` return a new posterior and leave this one valid, so
a model that threads are predicting from can be updated beside them.

Methods (``method`` of ``GprModel.fit``):

* ``exact`` (``exact.py``): eq. 16 as it stands, with rank-one Cholesky updates.
* ``local`` (``local.py``): exact GPR on the nearest examples of each query.

Why local above ``EXACT_MAX_EXAMPLES``, and not inducing points:
docs/decisions/local-gpr.md.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from scipy.spatial.distance import cdist

from server.learning.gpr.hyper import JITTER, KernelParams
from server.learning.validation import FloatArray


def kernel(A: FloatArray, B: FloatArray, params: KernelParams) -> FloatArray:
    """s^2 exp(-|(a - b) / l|^2 / 2) without the white term. Shapes (n, K), (m, K) -> (n, m).

    cdist computes the differences directly: the expanded |a|^2 + |b|^2 - 2 a.b form loses
    the small distances that an ill-conditioned K (noise 1e-6) is sensitive to."""
    il = 1.0 / params.length_scales
    return params.amplitude * np.exp(-0.5 * cdist(A * il, B * il, "sqeuclidean"))


def gram(X: FloatArray, params: KernelParams) -> FloatArray:
    """K(X, X) + (n^2 + jitter) I, the matrix eq. 16 inverts. Shape (n, n)."""
    K = kernel(X, X, params)
    K[np.diag_indices_from(K)] += params.noise + JITTER
    return K


class Posterior(ABC):
    """Posterior mean and latent std of the normalised outputs (white noise excluded)."""

    def __init__(self, X: FloatArray, params: KernelParams) -> None:
        self.X = X
        self.params = params

    @property
    def n(self) -> int:
        return int(self.X.shape[0])

    @abstractmethod
    def mean_and_std(self, z: FloatArray) -> tuple[FloatArray, float]:
        """Mean Shape (P_var,) and latent std at one normalised query ``z`` Shape (K,)."""

    @abstractmethod
    def latent_std(self, Z: FloatArray) -> FloatArray:
        """Latent std at normalised queries. Shape (m, K) -> (m,)."""

    @abstractmethod
    def appended(self, X_new: FloatArray, Y_new: FloatArray) -> Posterior:
        """This posterior with examples appended (after the existing rows, in order)."""

    @abstractmethod
    def without(self, indices: Sequence[int]) -> Posterior:
        """This posterior without the example rows ``indices`` (others keep their order)."""

    @property
    @abstractmethod
    def nbytes(self) -> int:
        """Memory held by the arrays of this posterior [bytes]."""


def latent_std_from(params: KernelParams, v: FloatArray) -> FloatArray:
    """sqrt(s^2 - |v|^2) per column of v = L^-1 k. Shape (n, m) -> (m,)."""
    return np.sqrt(np.maximum(params.amplitude - np.einsum("nm,nm->m", v, v), 0.0))
