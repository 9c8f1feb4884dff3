"""Regressions that fit eq. 2-6 to demonstrated positions: the weights w, start y0, goal g.

The paper only asks that the weights be "estimated with regression such that the DMP encodes
the desired trajectory" (§II-A). Two regressions are offered (``smoothing``):

- ``auto`` (default): fit the positions themselves. For a fixed tau the rollout of eq. 2-4
  is linear in (y0, g, w): y(t) = y0 a(t) + g b(t) + sum_i w_i c_i(t), where a is the
  response to the start at rest, b to the goal's input alpha_z beta_z and c_i to basis i's
  input x psi_i / sum psi (``dmp_dynamics.Transition`` integrates them exactly, at the fit
  step). Least squares over every sample then needs no derivative of the data, so sensor
  noise averages out instead of being differentiated twice; y0 and g are fitted too (the
  first and last samples are as noisy as the rest). Why: with 0.2-1 mm of noise the
  classic fit lies 4-390 mm from the clean path (docs/decisions/dmp-fit.md).
- ``none``: the classic fit (Ijspeert et al.): the forcing term from second-order finite
  differences of the raw samples, y0 and g the first and last sample. Exact for clean,
  synthetic data; it amplifies noise by 1/dt^2.
- a window [s]: the positions are smoothed first by a zero-phase Savitzky-Golay filter
  (quadratic, on the samples resampled at their median spacing), then fitted as ``auto``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache

import numpy as np

from server.learning.basis import RbfBasis
from server.learning.dmp_dynamics import Transition
from server.learning.errors import InvalidInputError
from server.learning.phase import DmpPhase
from server.learning.validation import FloatArray

SMOOTHING_MODES = ("auto", "none")
#: The step at which the position fit integrates eq. 2-3 [s]: the robots' control period, so
#: a fitted DMP's rollout in the engine is the fitted curve itself (shorter movements use
#: tau / 100).
FIT_DT_S = 1e-3
#: Ridge term relative to the mean diagonal of the (column-scaled) normal equations of w.
RIDGE_RELATIVE = 1e-8
#: The position fit holds the rollout at its goal from tau to this many times tau.
REST_AFTER = 2.0
REST_WEIGHT = 0.01
#: Longest smoothing window [s]: beyond it the filter is the movement's trend, not noise.
MAX_WINDOW_S = 10.0

Smoothing = str | float


def check_smoothing(value: object, field: str = "smoothing") -> Smoothing:
    """``"auto"``, ``"none"`` or a window in (0, MAX_WINDOW_S] s (a number)."""
    if isinstance(value, str):
        if value not in SMOOTHING_MODES:
            raise InvalidInputError(
                field, f"must be 'auto', 'none' or a window in seconds, got {value!r}"
            )
        return value
    if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
        raise InvalidInputError(field, f"must be 'auto', 'none' or a number, got {value!r}")
    window = float(value)
    if not math.isfinite(window) or not 0.0 < window <= MAX_WINDOW_S:
        raise InvalidInputError(
            field, f"a smoothing window must lie in (0, {MAX_WINDOW_S:g}] s, got {value!r}"
        )
    return window


@dataclass(frozen=True)
class Regression:
    """Fitted parameters: ``w`` Shape (D, N), ``y0`` and ``g`` Shape (D,) [m]; ``used_m``:
    the positions fitted, per demonstration (smoothed with a window, else as given)."""

    w: FloatArray
    y0: FloatArray
    g: FloatArray
    used_m: tuple[FloatArray, ...] = ()
    #: The position fit's residual at the samples, Shape (n, D) [m] (empty for ``none``).
    residual_m: FloatArray = field(default_factory=lambda: np.zeros((0, 3)))


def regress(
    times_s: Sequence[FloatArray],
    positions_m: Sequence[FloatArray],
    tau_s: float,
    basis: RbfBasis,
    alpha_z: float,
    beta_z: float,
    smoothing: Smoothing,
) -> Regression:
    """The fit ``smoothing`` names, of demonstrations aligned on [0, ``tau_s``]: times
    Shape (n_i,) and positions Shape (n_i, D) each."""
    if smoothing == "none":
        if len(times_s) != 1:
            raise InvalidInputError(
                "smoothing", "'none' fits one demonstration; several need 'auto' or a window"
            )
        fitted = forcing_regression(times_s[0], positions_m[0], tau_s, basis, alpha_z, beta_z)
        return replace(fitted, used_m=tuple(positions_m))
    used = tuple(
        positions_m
        if isinstance(smoothing, str)
        else [savitzky_golay(t, y, smoothing) for t, y in zip(times_s, positions_m, strict=True)]
    )
    t_all, y_all = np.concatenate(times_s), np.concatenate(used)
    # Each demonstration weighs the same, whatever its sampling rate (mean weight 1).
    n = np.array([t.size for t in times_s])
    weights = np.repeat(n.sum() / (n.size * n), n) if n.size > 1 else None
    fitted = position_regression(t_all, y_all, tau_s, basis, alpha_z, beta_z, weights)
    return replace(fitted, used_m=used)


def forcing_regression(
    t_s: FloatArray, y_m: FloatArray, tau_s: float, basis: RbfBasis, alpha_z: float, beta_z: float
) -> Regression:
    """The classic fit (``none``): eq. 2 with z = tau y_dot solved for the forcing term at
    every sample, y_dot and y_ddot by second-order central differences on the (possibly
    non-uniform) grid, then ridge-regularised least squares on eq. 5."""
    y_dot = np.gradient(y_m, t_s, axis=0, edge_order=2)
    y_ddot = np.gradient(y_dot, t_s, axis=0, edge_order=2)
    y0, g = y_m[0], y_m[-1]
    f_target = tau_s**2 * y_ddot - alpha_z * (beta_z * (g - y_m) - tau_s * y_dot)
    x = DmpPhase(basis.alpha).x_of_time(t_s, tau_s)
    A = x[:, None] * basis.normalized(x)  # Shape (n, N)
    gram = A.T @ A
    ridge = RIDGE_RELATIVE * np.trace(gram) / basis.n_basis
    w = np.linalg.solve(gram + ridge * np.eye(basis.n_basis), A.T @ f_target).T
    return Regression(w=w, y0=np.array(y0), g=np.array(g))


def position_regression(
    t_s: FloatArray,
    y_m: FloatArray,
    tau_s: float,
    basis: RbfBasis,
    alpha_z: float,
    beta_z: float,
    weights: FloatArray | None = None,
) -> Regression:
    """Least squares of the rollout's positions at ``t_s`` Shape (n,) (times in [0, tau],
    any order, several demonstrations stacked) against ``y_m`` Shape (n, D), each sample
    weighted by ``weights`` Shape (n,) (default 1).

    A demonstration ends at rest at its goal, and a DMP is a point attractor: after tau the
    rollout must stay at g. Samples at the demonstration's own rate over (tau, REST_AFTER
    tau] say so (y(t) - g = 0); without them the last bases, barely seen before tau, take
    any value, and a rollout with a new goal or longer than tau drifts off (18 mm at 1.5 tau).
    """
    spacing = tau_s / max(1, t_s.size - 1)
    t_rest = np.arange(tau_s + spacing, REST_AFTER * tau_s + 0.5 * spacing, spacing)
    G = design_matrix(np.concatenate([t_s, t_rest]), tau_s, basis, alpha_z, beta_z)
    G[t_s.size :, 1] -= 1.0  # rows at rest: y(t) - g
    target = np.concatenate([y_m, np.zeros((t_rest.size, y_m.shape[1]))])
    w_demo = np.ones(t_s.size) if weights is None else weights
    root = np.sqrt(np.concatenate([w_demo, np.full(t_rest.size, REST_WEIGHT * np.mean(w_demo))]))
    G, target = G * root[:, None], target * root[:, None]
    # Columns differ by orders of magnitude (a basis response is ~1e-4 of a unit start):
    # scale them to unit norm, so the ridge and the solve see a well-conditioned system.
    scale = np.linalg.norm(G, axis=0)
    scale[scale == 0.0] = 1.0
    Gs = G / scale
    gram = Gs.T @ Gs
    ridge = np.zeros(gram.shape[0])
    ridge[2:] = RIDGE_RELATIVE * np.trace(gram[2:, 2:]) / basis.n_basis  # w only
    theta = np.linalg.solve(gram + np.diag(ridge), Gs.T @ target) / scale[:, None]  # (N+2, D)
    residual = (target - G @ theta)[: t_s.size] / root[: t_s.size, None]
    return Regression(
        w=theta[2:].T.copy(), y0=theta[0].copy(), g=theta[1].copy(), residual_m=residual
    )


def design_matrix(
    t_s: FloatArray, tau_s: float, basis: RbfBasis, alpha_z: float, beta_z: float
) -> FloatArray:
    """[a(t), b(t), c_1(t), ..., c_N(t)] at ``t_s``: the rollout's position is this times
    [y0, g, w_1, ..., w_N] (per dimension). Shape (n, N + 2)."""
    dt = min(FIT_DT_S, tau_s / 100.0)
    n_steps = max(1, math.ceil(max(tau_s, float(t_s.max())) / dt - 1e-9))
    grid = dt * np.arange(n_steps + 1)
    y = unit_responses(tau_s, dt, n_steps, basis, alpha_z, beta_z)
    # Linear interpolation between 1 ms samples of a smooth response: error ~ dt^2 y'' / 8.
    return np.stack([np.interp(t_s, grid, y[:, j]) for j in range(y.shape[1])], axis=1)


@lru_cache(maxsize=32)
def unit_responses(
    tau_s: float, dt_s: float, n_steps: int, basis: RbfBasis, alpha_z: float, beta_z: float
) -> FloatArray:
    """The rollout's position at each of ``n_steps + 1`` steps of ``dt_s`` for a unit start,
    a unit goal and each unit weight. Shape (n_steps + 1, N + 2), read-only.

    It depends on the DMP's constants and duration only, not on the demonstration, so it is
    kept: every query of an expand job (one duration) fits its DMP with the same one, and an
    integration costs 5 ms of Python per fit.
    """
    x = DmpPhase(basis.alpha).x_of_time(dt_s * np.arange(n_steps + 1), tau_s)
    inputs = np.empty((n_steps + 1, basis.n_basis + 2))
    inputs[:, 0] = 0.0  # a: the start, no input
    inputs[:, 1] = alpha_z * beta_z  # b: the goal's term of eq. 2
    inputs[:, 2:] = x[:, None] * basis.normalized(x)  # c_i: eq. 5 with w_i = 1
    start = np.zeros((2, basis.n_basis + 2))
    start[0, 0] = 1.0  # y(0) = y0, at rest
    y = Transition(tau_s, dt_s, alpha_z, beta_z).integrate(inputs, start)[:, 0, :]
    y.setflags(write=False)
    return y


def savitzky_golay(t_s: FloatArray, y_m: FloatArray, window_s: float) -> FloatArray:
    """``y_m`` Shape (n, D) smoothed by a quadratic, zero-phase Savitzky-Golay filter of
    ``window_s`` [s], applied on the samples resampled at their median spacing (the filter
    needs a uniform grid) and read back at ``t_s``."""
    dt = float(np.median(np.diff(t_s)))
    grid = np.arange(t_s[0], t_s[-1] + 0.5 * dt, dt)
    uniform = np.stack([np.interp(grid, t_s, y_m[:, d]) for d in range(y_m.shape[1])], axis=1)
    length = round(window_s / dt) | 1  # odd
    if length < 5:
        raise InvalidInputError(
            "smoothing",
            f"a window of {window_s:g} s spans {length} samples at this rate; it needs >= 5 "
            f"(>= {5 * dt:.3g} s)",
        )
    if length > grid.size:
        raise InvalidInputError(
            "smoothing", f"a window of {window_s:g} s is longer than the demonstration"
        )
    # imported here: the DMP itself needs numpy only, and cmpdb.runtime loads it on a robot
    from scipy.signal import savgol_filter

    smooth = savgol_filter(uniform, length, polyorder=2, axis=0, mode="interp")
    return np.stack([np.interp(t_s, grid, smooth[:, d]) for d in range(y_m.shape[1])], axis=1)
