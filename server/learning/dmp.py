"""Cartesian position DMP (eq. 2-6): one phase x shared by D transformation systems.

    tau z_dot = alpha_z (beta_z (g - y) - z) + f(x)        (2)
    tau y_dot = z                                           (3)
    tau x_dot = -alpha_x x / (1 + h)                        (4)
    f(x)      = x sum_i psi_i(x) w_i / sum_i psi_i(x)       (5, 6)

Eq. 5 is written without the factor x in the paper; we keep it, as in Ude et al. [20], so the
forcing term vanishes with the phase and every execution converges to the goal g.

Defaults: alpha_z = 48, beta_z = alpha_z / 4 = 12 (critically damped), alpha_x = 3
(x(tau) = exp(-3) ~ 0.05 at the end of the movement), tau = demonstration duration [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from server.learning.basis import RbfBasis
from server.learning.dmp_dynamics import Transition
from server.learning.dmp_fit import Regression, Smoothing, check_smoothing, regress
from server.learning.errors import InvalidInputError
from server.learning.validation import (
    FloatArray,
    bounded_array,
    finite_array,
    in_range,
    increasing_times,
    positive,
)

ALPHA_Z = 48.0
BETA_Z = ALPHA_Z / 4.0
ALPHA_X = 3.0
#: Limits on stored DMPs, far beyond any reach (the catalogue's arms measure 0.4 m and 1.3 m
#: from base to last body; the 14 cm reach DMPs' forcing weights peak at 145): only there so
#: eq. 2-4 can never overflow to Inf or NaN.
MAX_ABS_POSITION_M = 100.0
MAX_ABS_FORCING_W = 1e9
DURATION_RANGE_S = (1e-3, 1e4)
MAX_GAIN = 1e4  # alpha_z, beta_z
#: x(tau) = exp(-alpha_x): past ~50 the basis centres of eq. 6 crowd below 1e-22 and their
#: widths 1 / spacing^2 overflow (1 to 8 is usual).
MAX_ALPHA_X = 50.0


@dataclass(frozen=True)
class DmpTrajectory:
    """Desired motion sampled at ``times_s``. Positions Shape (n, D) [m], velocities [m/s], ..."""

    times_s: FloatArray
    x: FloatArray
    p_d: FloatArray
    p_dot_d: FloatArray
    p_ddot_d: FloatArray


@dataclass(frozen=True)
class Dmp:
    """A fitted DMP. ``w`` Shape (D, N); ``y0``, ``g`` Shape (D,) [m]; ``tau_s`` [s]."""

    w: FloatArray
    y0: FloatArray
    g: FloatArray
    tau_s: float
    alpha_z: float = ALPHA_Z
    beta_z: float = BETA_Z
    alpha_x: float = ALPHA_X

    def __post_init__(self) -> None:
        w = bounded_array("dmp.w", self.w, (None, None), MAX_ABS_FORCING_W, "m")
        n_dof, n_basis = w.shape
        if n_dof < 1 or n_basis < 2:
            raise InvalidInputError("dmp.w", f"needs >= 1 DOF and >= 2 bases, got {w.shape}")
        object.__setattr__(self, "w", w)
        for name in ("y0", "g"):
            value = bounded_array(
                f"dmp.{name}", getattr(self, name), (n_dof,), MAX_ABS_POSITION_M, "m"
            )
            object.__setattr__(self, name, value)
        object.__setattr__(self, "tau_s", in_range("dmp.tau_s", self.tau_s, *DURATION_RANGE_S, "s"))
        for name, limit in (("alpha_z", MAX_GAIN), ("beta_z", MAX_GAIN), ("alpha_x", MAX_ALPHA_X)):
            object.__setattr__(
                self, name, in_range(f"dmp.{name}", getattr(self, name), 0.0, limit, "")
            )

    @property
    def n_dof(self) -> int:
        return int(self.w.shape[0])

    @property
    def n_basis(self) -> int:
        return int(self.w.shape[1])

    @property
    def basis(self) -> RbfBasis:
        return RbfBasis(self.n_basis, self.alpha_x)

    @classmethod
    def fit(
        cls,
        times_s: ArrayLike,
        positions: ArrayLike,
        *,
        n_basis: int = 30,
        alpha_z: float = ALPHA_Z,
        beta_z: float | None = None,
        alpha_x: float = ALPHA_X,
        smoothing: Smoothing = "auto",
    ) -> Dmp:
        """Fit from one demonstration (several: ``demonstration.fit_dmp``).

        Args:
          times_s: sample times [s], strictly increasing, possibly non-uniform. Shape (n,).
          positions: positions [m]. Shape (n, D).
          smoothing: ``"auto"`` (least squares on the positions, no derivative of the data),
            ``"none"`` (the classic fit on finite differences) or a Savitzky-Golay window [s]
            applied before the ``auto`` fit (``dmp_fit``).
        """
        t, y, basis = checked_demonstration(times_s, positions, n_basis, alpha_x)
        beta = alpha_z / 4.0 if beta_z is None else beta_z
        tau = float(t[-1])
        fitted = regress([t], [y], tau, basis, alpha_z, beta, check_smoothing(smoothing))
        return cls.from_regression(fitted, tau, alpha_z=alpha_z, beta_z=beta, alpha_x=alpha_x)

    @classmethod
    def from_regression(
        cls, fitted: Regression, tau_s: float, *, alpha_z: float, beta_z: float, alpha_x: float
    ) -> Dmp:
        """The DMP of fitted parameters; weights beyond the bounds name the positions."""
        if not np.all(np.abs(fitted.w) <= MAX_ABS_FORCING_W):  # also catches NaN
            raise InvalidInputError(
                "positions",
                f"fits forcing weights beyond +-{MAX_ABS_FORCING_W:g} m: accelerations far "
                "too large for the duration",
            )
        return cls(
            w=fitted.w,
            y0=fitted.y0,
            g=fitted.g,
            tau_s=tau_s,
            alpha_z=alpha_z,
            beta_z=beta_z,
            alpha_x=alpha_x,
        )

    def forcing(self, x: ArrayLike) -> FloatArray:
        """f(x) of eq. 5. Shape (..., D)."""
        x_arr = np.asarray(x, dtype=np.float64)
        return x_arr[..., None] * (self.basis.normalized(x_arr) @ self.w.T)

    def rollout(
        self,
        dt_s: float,
        *,
        tau_s: float | None = None,
        g: ArrayLike | None = None,
        y0: ArrayLike | None = None,
        duration_s: float | None = None,
        h: float | ArrayLike = 0.0,
    ) -> DmpTrajectory:
        """Integrate eq. 2-4 at ``dt_s`` from rest at ``y0``.

        Args:
          tau_s: temporal scaling [s]; default the demonstration duration.
          g, y0: new goal / start [m]. Shape (D,).
          duration_s: how long to integrate [s]; default ``tau_s``.
          h: slow-down feedback of eq. 4, a scalar or one value per step, Shape (n_steps,).
        """
        dt = positive("dt", dt_s)
        tau = self.tau_s if tau_s is None else positive("tau", tau_s)
        goal = self.g if g is None else finite_array("g", g, (self.n_dof,))
        start = self.y0 if y0 is None else finite_array("y0", y0, (self.n_dof,))
        duration = tau if duration_s is None else positive("duration", duration_s)
        n_steps = max(1, math.ceil(duration / dt - 1e-9))
        h_steps = np.broadcast_to(np.asarray(h, dtype=np.float64), (n_steps,))
        if not np.all(np.isfinite(h_steps)) or np.any(h_steps < 0.0):
            raise InvalidInputError("h", "must be finite and >= 0")
        az, bz = self.alpha_z, self.beta_z
        # Eq. 4 is exact per step for piecewise-constant h: x_{k+1} = x_k exp(-a dt / (tau(1+h))).
        decay = -self.alpha_x * dt / (tau * (1.0 + h_steps))
        x = np.exp(np.concatenate([[0.0], np.cumsum(decay)]))
        f = self.forcing(x)  # Shape (n + 1, D)
        # Eq. 2-3 integrated exactly for u linear between samples (``dmp_dynamics``).
        u = az * bz * goal + f
        states = Transition(tau, dt, az, bz).integrate(u, np.stack([start, np.zeros(self.n_dof)]))
        y, z = states[:, 0], states[:, 1]
        p_ddot = (az * (bz * (goal - y) - z) + f) / tau**2
        times = dt * np.arange(n_steps + 1, dtype=np.float64)
        return DmpTrajectory(times_s=times, x=x, p_d=y, p_dot_d=z / tau, p_ddot_d=p_ddot)

    def to_dict(self) -> dict[str, Any]:
        return {
            "w": self.w.tolist(),
            "y0": self.y0.tolist(),
            "g": self.g.tolist(),
            "tau_s": self.tau_s,
            "alpha_z": self.alpha_z,
            "beta_z": self.beta_z,
            "alpha_x": self.alpha_x,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Dmp:
        try:
            return cls(**{key: data[key] for key in cls.__dataclass_fields__})
        except KeyError as exc:
            raise InvalidInputError(f"dmp.{exc.args[0]}", "missing") from None


def checked_demonstration(
    times_s: ArrayLike, positions: ArrayLike, n_basis: int, alpha_x: float, prefix: str = ""
) -> tuple[FloatArray, FloatArray, RbfBasis]:
    """(times from 0 [s] Shape (n,), positions [m] Shape (n, D), the basis), checked; errors
    name ``<prefix>.times`` / ``<prefix>.positions`` (plain ``times`` without a prefix)."""
    at = f"{prefix}." if prefix else ""
    t = increasing_times(f"{at}times", times_s)
    if t.size < 3:  # y_ddot of eq. 2: second-order differences take 3 samples
        raise InvalidInputError(f"{at}times", f"needs at least 3 samples, got {t.size}")
    y = bounded_array(f"{at}positions", positions, (t.size, None), MAX_ABS_POSITION_M, "m")
    if isinstance(n_basis, bool) or not isinstance(n_basis, int | np.integer):
        raise InvalidInputError("n_basis", f"must be an integer, got {n_basis!r}")
    basis = RbfBasis(int(n_basis), alpha_x)  # validates its range
    if t.size < basis.n_basis:
        raise InvalidInputError(
            f"{at}positions", f"{t.size} samples is fewer than n_basis = {basis.n_basis}"
        )
    t = t - t[0]
    in_range(f"{at}times", float(t[-1]), *DURATION_RANGE_S, "s (the duration)")
    return t, np.asarray(y), basis
