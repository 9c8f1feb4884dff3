"""Demonstrations as measurements: one or several recordings of a movement, fitted as one DMP.

A recording carries sensor noise, its own sampling and its own pace. ``fit_dmp`` aligns the
demonstrations in time, fits one DMP to all of them (``dmp_fit``: by default on the
positions, so nothing noisy is differentiated) and reports how well it fits and how far the
demonstrations disagree.

Alignment: linear time normalization. Each demonstration i of duration T_i is mapped onto
the mean duration tau = mean(T_i) by t' = t tau / T_i, so their starts, ends and every
fraction of the way match. A person repeating a movement changes its pace more than its
shape; a warping of time that bends one recording onto another (DTW) would also hide real
disagreement in the shape, which the spread below is there to show.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from server.learning.dmp import ALPHA_X, ALPHA_Z, MAX_ABS_POSITION_M, Dmp, checked_demonstration
from server.learning.dmp_fit import (
    Smoothing,
    check_smoothing,
    position_regression,
    regress,
)
from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, bounded_array, increasing_times

#: The most demonstrations of one movement fitted together.
MAX_DEMONSTRATIONS = 32
#: The keys of ``FitReport.to_dict`` that hold one value per demonstration, and one in all.
_PER_DEMONSTRATION = ("spread_mean_m", "spread_max_m", "durations_s")
_SCALARS = ("residual_rms_m", "residual_max_m", "noise_rms_m")
#: Bound of every number of a report read back [m or s]: a DMP's durations end at 1e4 s,
#: and its positions at +-100 m, so no distance of a fit exceeds 1e3 m.
_MAX_REPORTED = 1e4


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A recording: ``times_s`` Shape (n,) [s], strictly increasing (any start, any
    spacing), ``positions_m`` Shape (n, 3) [m] of the end effector in the base frame."""

    times_s: FloatArray
    positions_m: FloatArray

    def __post_init__(self) -> None:
        t = increasing_times("times", self.times_s)
        y = bounded_array("positions", self.positions_m, (t.size, 3), MAX_ABS_POSITION_M, "m")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "positions_m", y)

    @classmethod
    def of(cls, times_s: ArrayLike, positions_m: ArrayLike) -> Demonstration:
        return cls(np.asarray(times_s, dtype=np.float64), np.asarray(positions_m, np.float64))

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])


@dataclass(frozen=True)
class FitReport:
    """How a DMP fits its demonstrations [m].

    ``residual_rms_m`` / ``residual_max_m``: distance of every sample (aligned) from the fitted
    path; ``noise_rms_m``: the measurement noise the fit assumed, per axis (``auto``: the
    residual of each demonstration fitted alone, corrected for the N + 2 fitted parameters;
    a window: what the filter removed; ``none``: 0, the samples are taken as exact);
    ``spread_mean_m`` / ``spread_max_m``: per demonstration, its mean and largest distance
    from the fitted path (large when the demonstrations disagree); ``durations_s``: each
    demonstration's duration before alignment.
    """

    smoothing: Smoothing
    n_samples: int
    residual_rms_m: float
    residual_max_m: float
    noise_rms_m: float
    spread_mean_m: tuple[float, ...]
    spread_max_m: tuple[float, ...]
    durations_s: tuple[float, ...]

    @property
    def n_demonstrations(self) -> int:
        return len(self.durations_s)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], field: str = "fit") -> FitReport:
        """The report of ``to_dict`` (an import's), checked: errors name ``field.<key>``."""
        try:
            n_demos, n_samples = data["n_demonstrations"], data["n_samples"]
            lists = {key: data[key] for key in _PER_DEMONSTRATION}
            scalars = {key: data[key] for key in _SCALARS}
            smoothing = check_smoothing(data["smoothing"], f"{field}.smoothing")
        except KeyError as exc:
            raise InvalidInputError(f"{field}.{exc.args[0]}", "missing") from None
        for key, value in (("n_demonstrations", n_demos), ("n_samples", n_samples)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InvalidInputError(f"{field}.{key}", f"must be an integer >= 1, got {value!r}")
        if n_demos > MAX_DEMONSTRATIONS:
            raise InvalidInputError(
                f"{field}.n_demonstrations", f"must be at most {MAX_DEMONSTRATIONS}"
            )
        values: dict[str, Any] = {}
        for key, value in {**scalars, **lists}.items():
            shape = (n_demos,) if key in lists else ()
            array = bounded_array(f"{field}.{key}", value, shape, _MAX_REPORTED, "")
            if np.any(array < 0.0):
                raise InvalidInputError(f"{field}.{key}", "must be >= 0")
            values[key] = tuple(float(v) for v in array) if shape else float(array)
        return cls(smoothing=smoothing, n_samples=n_samples, **values)

    def to_dict(self) -> dict[str, Any]:
        return {
            "smoothing": self.smoothing,
            "n_demonstrations": self.n_demonstrations,
            "n_samples": self.n_samples,
            "residual_rms_m": self.residual_rms_m,
            "residual_max_m": self.residual_max_m,
            "noise_rms_m": self.noise_rms_m,
            "spread_mean_m": list(self.spread_mean_m),
            "spread_max_m": list(self.spread_max_m),
            "durations_s": list(self.durations_s),
        }


def fit_dmp(
    demonstrations: Sequence[Demonstration],
    *,
    n_basis: int = 30,
    smoothing: Smoothing = "auto",
    alpha_z: float = ALPHA_Z,
    alpha_x: float = ALPHA_X,
) -> tuple[Dmp, FitReport]:
    """One DMP fitted to every demonstration (aligned to their mean duration) and its report.

    With ``smoothing`` ``"none"`` (the classic fit, which differentiates the samples) only one
    demonstration can be fitted.
    """
    demos = list(demonstrations)
    if not 1 <= len(demos) <= MAX_DEMONSTRATIONS:
        raise InvalidInputError(
            "demonstrations", f"needs 1 to {MAX_DEMONSTRATIONS}, got {len(demos)}"
        )
    mode = check_smoothing(smoothing)
    aligned = [
        checked_demonstration(d.times_s, d.positions_m, n_basis, alpha_x, f"demonstrations.{i}")
        for i, d in enumerate(demos)
    ]
    basis = aligned[0][2]
    tau = float(np.mean([t[-1] for t, _y, _b in aligned]))
    times = [t * (tau / t[-1]) for t, _y, _b in aligned]
    raw = [y for _t, y, _b in aligned]
    beta = alpha_z / 4.0
    fitted = regress(times, raw, tau, basis, alpha_z, beta, mode)
    dmp = Dmp.from_regression(fitted, tau, alpha_z=alpha_z, beta_z=beta, alpha_x=alpha_x)
    path = dmp.rollout(min(1e-3, tau / 100.0))
    distances = [
        np.linalg.norm(y - _path_at(path.times_s, path.p_d, t), axis=1)
        for t, y in zip(times, raw, strict=True)
    ]
    every = np.concatenate(distances)
    if mode == "none":
        noise = 0.0
    elif isinstance(mode, str):
        noise = _noise_rms_m(times, raw, tau, dmp)
    else:
        removed = np.concatenate([y - s for y, s in zip(raw, fitted.used_m, strict=True)])
        noise = float(np.sqrt(np.mean(removed**2)))
    report = FitReport(
        smoothing=mode,
        n_samples=int(every.size),
        residual_rms_m=float(np.sqrt(np.mean(every**2))),
        residual_max_m=float(every.max()),
        noise_rms_m=noise,
        spread_mean_m=tuple(float(d.mean()) for d in distances),
        spread_max_m=tuple(float(d.max()) for d in distances),
        durations_s=tuple(d.duration_s for d in demos),
    )
    return dmp, report


def _path_at(grid_s: FloatArray, path_m: FloatArray, t_s: FloatArray) -> FloatArray:
    return np.stack([np.interp(t_s, grid_s, path_m[:, d]) for d in range(3)], axis=1)


def _noise_rms_m(times: list[FloatArray], raw: list[FloatArray], tau_s: float, dmp: Dmp) -> float:
    """Per-axis rms of each demonstration's residual when fitted alone (the N + 2
    parameters per axis discounted), pooled: the part of the samples no smooth movement
    explains, i.e. the sensor's noise."""
    squares, dof = 0.0, 0
    for t, y in zip(times, raw, strict=True):
        alone = position_regression(t, y, tau_s, dmp.basis, dmp.alpha_z, dmp.beta_z)
        squares += float(np.sum(alone.residual_m**2))
        dof += y.size - (dmp.n_basis + 2) * y.shape[1]
    return float(np.sqrt(squares / dof)) if dof > 0 else 0.0
