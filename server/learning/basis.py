"""Radial basis functions on a decaying phase (eq. 6), shared by the DMP (eq. 5) and TP (eq. 8).

Placement convention: for a phase z(t) = exp(-alpha t / tau), the N centres sit at equal
*time* intervals over the movement, c_i = exp(-alpha i / (N - 1)), i = 0..N-1, so every basis
covers the same share of the duration. Widths come from the neighbour spacing,
h_i = width_factor / (c_{i+1} - c_i)^2 (the last basis reuses its left neighbour's spacing);
with width_factor = 1 neighbouring bases cross at exp(-1/4) ~ 0.78 of their peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, positive

#: Below this activation a basis is treated as inactive (RLS skips it, see rls.py).
PSI_FLOOR = 1e-10


@dataclass(frozen=True)
class RbfBasis:
    """N Gaussian bases psi_i(z) = exp(-h_i (z - c_i)^2) on a phase decaying at rate ``alpha``."""

    n_basis: int
    alpha: float
    width_factor: float = 1.0
    c: FloatArray = field(init=False, repr=False, compare=False)
    h: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if int(self.n_basis) != self.n_basis or self.n_basis < 2:
            raise InvalidInputError("n_basis", f"must be an integer >= 2, got {self.n_basis!r}")
        positive("alpha", self.alpha)
        positive("width_factor", self.width_factor)
        c = np.exp(-self.alpha * np.linspace(0.0, 1.0, self.n_basis))
        spacing = np.abs(np.diff(c))
        spacing = np.append(spacing, spacing[-1])
        h = self.width_factor / spacing**2
        c.setflags(write=False)
        h.setflags(write=False)
        object.__setattr__(self, "c", c)
        object.__setattr__(self, "h", h)

    def psi(self, z: ArrayLike) -> FloatArray:
        """Activations (eq. 6). Shape (..., N) for a phase of shape (...)."""
        z_arr = np.asarray(z, dtype=np.float64)[..., None]
        return np.exp(-self.h * (z_arr - self.c) ** 2)

    def normalized(self, z: ArrayLike) -> FloatArray:
        """psi_i / sum_k psi_k, the weights of eq. 5 and 8. Shape (..., N).

        Far outside the centres every psi underflows; the nearest basis then takes weight 1,
        which is the limit of the normalised form, instead of 0/0.
        """
        z_arr = np.asarray(z, dtype=np.float64)
        # Shift exponents by their maximum (log-sum-exp) so the ratio never underflows.
        log_psi = -self.h * (z_arr[..., None] - self.c) ** 2
        log_psi -= log_psi.max(axis=-1, keepdims=True)
        psi = np.exp(log_psi)
        return psi / psi.sum(axis=-1, keepdims=True)
