"""Eq. 2-3 discretized exactly: the transition the DMP's rollout and its fit share.

For a fixed tau, eq. 2-3 are linear in the state (y, z) with the input
u(t) = alpha_z beta_z g + f(x(t)):

    d/dt [y, z] = A [y, z] + [0, u / tau],
    A = [[0, 1 / tau], [-alpha_z beta_z / tau, -alpha_z / tau]]

With u linear between samples (first-order hold), one step of dt is exact:
s_{k+1} = Phi s_k + gamma_u u_k + gamma_v (u_{k+1} - u_k) / dt, whatever dt. The rollout integrates
it for the D dimensions; the position fit (``dmp_fit``) integrates it for the unit inputs of
every basis, so a fitted DMP reproduces exactly the positions its rollout will give.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from server.learning.validation import FloatArray


@dataclass(frozen=True, eq=False)
class Transition:
    """One step of eq. 2-3 for ``tau_s`` [s], ``dt_s`` [s] and the gains alpha_z, beta_z."""

    tau_s: float
    dt_s: float
    alpha_z: float
    beta_z: float
    Phi: FloatArray = field(init=False, repr=False)  # Shape (2, 2)
    gamma_u: FloatArray = field(init=False, repr=False)  # Shape (2, 1)
    gamma_v: FloatArray = field(init=False, repr=False)  # Shape (2, 1)

    def __post_init__(self) -> None:
        tau, az, bz = self.tau_s, self.alpha_z, self.beta_z
        M = np.zeros((4, 4))
        M[:2, :2] = [[0.0, 1.0 / tau], [-az * bz / tau, -az / tau]]
        M[1, 2] = 1.0 / tau  # the input u enters z_dot as u / tau
        M[2, 3] = 1.0  # u's slope, held over the step
        E = expm(M * self.dt_s)
        object.__setattr__(self, "Phi", E[:2, :2])
        object.__setattr__(self, "gamma_u", E[:2, 2:3])
        object.__setattr__(self, "gamma_v", E[:2, 3:4])

    def integrate(self, u: FloatArray, start: FloatArray) -> FloatArray:
        """States at every sample for inputs ``u`` Shape (n + 1, K) from ``start`` Shape (2, K)
        ([y; z] per column). Shape (n + 1, 2, K)."""
        v = np.diff(u, axis=0) / self.dt_s
        drive = self.gamma_u[None] * u[:-1, None, :] + self.gamma_v[None] * v[:, None, :]
        states = np.empty((u.shape[0], 2, u.shape[1]))
        states[0] = start
        Phi = self.Phi
        for k in range(u.shape[0] - 1):
            states[k + 1] = Phi @ states[k] + drive[k]
        return states


def expm(M: FloatArray) -> FloatArray:
    """Matrix exponential by scaling and squaring of a Taylor series (small matrices only)."""
    norm = float(np.abs(M).sum(axis=1).max())
    squarings = max(0, math.ceil(math.log2(norm / 0.25))) if norm > 0.25 else 0
    S = M / 2.0**squarings
    result = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 18):
        term = term @ S / k
        result = result + term
    for _ in range(squarings):
        result = result @ result
    return result
