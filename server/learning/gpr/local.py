"""Local GPR: eq. 16 over the ``n_neighbours`` examples nearest each query.

Nearness is measured in the kernel's own metric, |(c - c') / l|, so the examples kept are
those with the largest k(c, c'); a KD-tree over X / l finds them in O(log n). Each query
then factorises an (m, m) matrix, m = ``n_neighbours``: O(m^3) per query, independent of n,
and O(n P) memory. Adding or removing an example is a new tree (O(n log n), ~ms at 10,000).

It is an approximation: the examples beyond the neighbourhood are dropped, which the
posterior mean hardly notices once the neighbourhood surrounds the query (the nearest
examples screen the rest), while the latent std, which every example lowers, comes out
larger than the exact one. Measured against exact GPR: docs/decisions/local-gpr.md and
tests/learning/test_gpr_scale.py.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import cholesky, solve_triangular
from scipy.spatial import cKDTree

from server.learning.gpr.hyper import KernelParams
from server.learning.gpr.posterior import Posterior, gram, kernel
from server.learning.gpr.rows import Rows
from server.learning.validation import FloatArray

#: Examples per local fit.
# why: the mean is within 2 % of exact at any m; 128 keeps p99 under 5 ms at 10,000 CMPs
# (docs/decisions/local-gpr.md)
N_NEIGHBOURS = 128


class LocalPosterior(Posterior):
    """Exact GPR on each query's nearest examples. ``Y`` Shape (n, P_var)."""

    def __init__(self, X: Rows, Y: Rows, params: KernelParams, n_neighbours: int) -> None:
        super().__init__(X.array, params)
        self._X_rows, self._Y_rows = X, Y
        self.Y = Y.array
        self.n_neighbours = int(n_neighbours)
        self._inv_length = 1.0 / params.length_scales
        self._tree = cKDTree(self.X * self._inv_length)

    @classmethod
    def fit(
        cls, X: FloatArray, Y: FloatArray, params: KernelParams, n_neighbours: int = N_NEIGHBOURS
    ) -> LocalPosterior:
        return cls(Rows(X), Rows(Y), params, n_neighbours)

    @property
    def nbytes(self) -> int:
        # The tree holds a scaled copy of X and an index per example.
        return int(2 * self.X.nbytes + self.Y.nbytes + 8 * self.n)

    def _local(self, z: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Neighbour indices Shape (m,), their factor L (m, m) and v = L^-1 k (m,)."""
        m = min(self.n_neighbours, self.n)
        _, idx = self._tree.query(z * self._inv_length, k=m)
        idx = np.atleast_1d(idx)
        Xl = self.X[idx]
        L = cholesky(gram(Xl, self.params), lower=True, check_finite=False, overwrite_a=True)
        k = kernel(Xl, z[None], self.params)[:, 0]
        return idx, L, solve_triangular(L, k, lower=True, check_finite=False)

    def mean_and_std(self, z: FloatArray) -> tuple[FloatArray, float]:
        idx, L, v = self._local(z)
        w = solve_triangular(L, v, lower=True, trans="T", check_finite=False)  # K^-1 k
        std = float(np.sqrt(max(self.params.amplitude - float(v @ v), 0.0)))
        return w @ self.Y[idx], std

    def latent_std(self, Z: FloatArray) -> FloatArray:
        out = np.empty(Z.shape[0])
        for j, z in enumerate(Z):
            v = self._local(z)[2]
            out[j] = np.sqrt(max(self.params.amplitude - float(v @ v), 0.0))
        return out

    def appended(self, X_new: FloatArray, Y_new: FloatArray) -> LocalPosterior:
        X, Y = self._X_rows.appended(X_new), self._Y_rows.appended(Y_new)
        return LocalPosterior(X, Y, self.params, self.n_neighbours)

    def without(self, indices: Sequence[int]) -> LocalPosterior:
        X, Y = self._X_rows.without(indices), self._Y_rows.without(indices)
        return LocalPosterior(X, Y, self.params, self.n_neighbours)
