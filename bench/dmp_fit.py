"""DMP fit of noisy demonstrations: how far the fitted DMP's rollout lies from the CLEAN path.

Each path is sampled at 100 Hz, 250 Hz and 1 kHz, Gaussian noise of 0, 0.2, 0.5 and 1 mm rms
per axis is added (3 seeds each; the worst is reported) and the same noisy samples are fitted
three ways, all with N = 30 bases:

- ``ours``: ``Dmp.fit`` with its default smoothing (``auto``: least squares on the positions);
- ``classic``: ``Dmp.fit(smoothing="none")``, the forcing term from second differences;
- ``movement_primitives``: that library's ``DMP`` (``imitate``, then ``open_loop`` at 1 ms),
  its own defaults otherwise. Where it cannot be imported, its column reads ``None`` and
  ``dmp_fit_movement_primitives`` says why.

The figure is the largest distance, over the movement [0, duration], of the 1 ms rollout from
the clean path [mm].

Paths (no recording made outside this project is stored in it; these stand in for them):
``curved 3-D 1.5 s`` (12 cm out, a 6 cm bow sideways, a 5 cm up-down wave; the path of
tests/learning/test_demonstration.py) and ``loop 2-D 2.5 s`` (12 cm across with a loop of
10 cm in the plane, crossing itself), both min-jerk timed, from rest to rest.

Goals (issue 22): ours <= 2 mm at <= 0.5 mm of noise, <= 4 mm at 1 mm; on a clean
demonstration, ours within 10 % of the classic fit's error.

Keys: ``dmp_fit_rows`` (one per path, rate and noise), ``dmp_fit_max_mm_<method>_<noise>``
(worst over paths and rates; noise in mm, e.g. ``0.5``), ``dmp_fit_clean_ratio`` (worst
ours / classic on clean data), ``dmp_fit_goals_met`` (1.0 or 0.0) and
``dmp_fit_movement_primitives`` (the version measured, or why it is absent).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.learning.dmp import Dmp

N_BASIS = 30
RATES_HZ = (100.0, 250.0, 1000.0)
NOISE_MM = (0.0, 0.2, 0.5, 1.0)
SEEDS = (0, 1, 2)
ROLLOUT_DT_S = 1e-3
#: Goal on the worst deviation from the clean path [mm], per noise level [mm rms].
GOAL_MM = {0.2: 2.0, 0.5: 2.0, 1.0: 4.0}
#: A clean demonstration: ours within this factor of the classic fit's error.
CLEAN_FACTOR = 1.1
#: Somewhere in coman_arm's workspace [m] (the fit does not depend on where).
ORIGIN_M = np.array([0.16, -0.14, -0.21])

Path = Callable[[np.ndarray], np.ndarray]


def _min_jerk_phase(times_s: np.ndarray, duration_s: float) -> np.ndarray:
    u = np.clip(times_s / duration_s, 0.0, 1.0)
    return np.asarray(10 * u**3 - 15 * u**4 + 6 * u**5)


def curved_3d(times_s: np.ndarray) -> np.ndarray:
    s = _min_jerk_phase(times_s, 1.5)
    side = 0.06 * np.sin(np.pi * s)
    return ORIGIN_M + np.stack([0.12 * s, side, 0.05 * np.sin(2 * np.pi * s)], axis=1)


def loop_2d(times_s: np.ndarray) -> np.ndarray:
    s = _min_jerk_phase(times_s, 2.5)
    x = 0.12 * s - 0.05 * np.sin(2 * np.pi * s)  # runs backwards near both ends: a loop
    y = 0.05 * (1.0 - np.cos(2 * np.pi * s))
    return ORIGIN_M + np.stack([x, y, np.zeros_like(s)], axis=1)


@dataclass(frozen=True)
class BenchPath:
    name: str
    duration_s: float
    clean: Path


PATHS = (BenchPath("curved 3-D 1.5 s", 1.5, curved_3d), BenchPath("loop 2-D 2.5 s", 2.5, loop_2d))

#: A fit: (times [s] Shape (n,), positions [m] Shape (n, 3)) -> (rollout times [s] Shape
#: (L,), rollout positions [m] Shape (L, 3)) at ROLLOUT_DT_S.
Fit = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


def max_deviation_mm(
    times_s: np.ndarray, positions_m: np.ndarray, clean: Path, duration_s: float
) -> float:
    """Largest distance [mm] of a rollout (``times_s`` Shape (L,), ``positions_m`` Shape
    (L, 3)) from ``clean(t)`` over its samples with t in [0, ``duration_s``]."""
    inside = times_s <= duration_s + 1e-9
    t = times_s[inside]
    return float(np.linalg.norm(positions_m[inside] - clean(t), axis=1).max() * 1e3)


def sampled(path: BenchPath, rate_hz: float, noise_mm: float, seed: int):
    """(times [s] Shape (n,), noisy positions [m] Shape (n, 3)) of ``path``."""
    times = np.arange(0.0, path.duration_s + 0.5 / rate_hz, 1.0 / rate_hz)
    # Its own draw per path, rate, noise level and seed (the fits share it).
    key = (PATHS.index(path), round(rate_hz), round(noise_mm * 1e3), seed)
    rng = np.random.default_rng(key)
    return times, path.clean(times) + rng.normal(0.0, noise_mm * 1e-3, (times.size, 3))


def ours(times_s: np.ndarray, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    traj = Dmp.fit(times_s, positions_m, n_basis=N_BASIS).rollout(ROLLOUT_DT_S)
    return traj.times_s, traj.p_d


def classic(times_s: np.ndarray, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fitted = Dmp.fit(times_s, positions_m, n_basis=N_BASIS, smoothing="none")
    traj = fitted.rollout(ROLLOUT_DT_S)
    return traj.times_s, traj.p_d


def movement_primitives_fit() -> tuple[Fit | None, str]:
    """The library's DMP as a ``Fit``, and its version; (None, why) where it is absent."""
    try:
        library = importlib.import_module("movement_primitives")
        dmp_module = importlib.import_module("movement_primitives.dmp")
    except ImportError as exc:  # not installed, or a dependency of it (pytransform3d) missing
        return None, f"unavailable: {exc}"

    def fit(times_s: np.ndarray, positions_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dmp = dmp_module.DMP(
            n_dims=positions_m.shape[1],
            execution_time=float(times_s[-1] - times_s[0]),
            dt=ROLLOUT_DT_S,
            int_dt=ROLLOUT_DT_S,
            n_weights_per_dim=N_BASIS,
        )
        dmp.imitate(times_s, positions_m)
        t, y = dmp.open_loop()
        return np.asarray(t), np.asarray(y)

    return fit, str(library.__version__)


def measure(path: BenchPath, rate_hz: float, noise_mm: float, fits: dict[str, Fit | None]):
    """Worst deviation [mm] over SEEDS of each fit (None where the fit is absent)."""
    worst: dict[str, float | None] = {
        name: (None if f is None else 0.0) for name, f in fits.items()
    }
    for seed in SEEDS if noise_mm > 0.0 else SEEDS[:1]:
        times, positions = sampled(path, rate_hz, noise_mm, seed)
        for name, fit in fits.items():
            if fit is None:
                continue
            error = max_deviation_mm(*fit(times, positions), path.clean, path.duration_s)
            # A fit that blows up (NaN) counts as infinitely far.
            error = error if np.isfinite(error) else float("inf")
            worst[name] = max(worst[name] or 0.0, error)
    return worst


def _cell(value: float | None) -> str:
    return "-" if value is None else f"{value:9.3f}"


def run() -> dict[str, Any]:
    mp_fit, mp_version = movement_primitives_fit()
    fits: dict[str, Fit | None] = {
        "ours": ours,
        "movement_primitives": mp_fit,
        "classic": classic,
    }
    rows: list[dict[str, Any]] = []
    for path in PATHS:
        for rate in RATES_HZ:
            for noise in NOISE_MM:
                worst = measure(path, rate, noise, fits)
                rows.append(
                    {"path": path.name, "rate_hz": rate, "noise_mm": noise}
                    | {f"{name}_max_mm": value for name, value in worst.items()}
                )
    figures: dict[str, Any] = {"dmp_fit_rows": rows, "dmp_fit_movement_primitives": mp_version}
    for name in fits:
        for noise in NOISE_MM:
            values = [r[f"{name}_max_mm"] for r in rows if r["noise_mm"] == noise]
            known = [v for v in values if v is not None]
            figures[f"dmp_fit_max_mm_{name}_{noise:g}"] = max(known) if known else None
    clean = [r for r in rows if r["noise_mm"] == 0.0]
    ratio = max(r["ours_max_mm"] / r["classic_max_mm"] for r in clean)
    figures["dmp_fit_clean_ratio"] = ratio
    failures = [
        f"{r['path']} {r['rate_hz']:g} Hz {r['noise_mm']:g} mm: ours {r['ours_max_mm']:.2f} mm"
        f" > {GOAL_MM[r['noise_mm']]:g} mm"
        for r in rows
        if r["noise_mm"] in GOAL_MM and r["ours_max_mm"] > GOAL_MM[r["noise_mm"]]
    ]
    if ratio > CLEAN_FACTOR:
        failures.append(f"clean: ours / classic = {ratio:.2f} > {CLEAN_FACTOR}")
    figures["dmp_fit_goals_met"] = 0.0 if failures else 1.0

    print(f"dmp_fit: max deviation from the clean path [mm], N = {N_BASIS}, worst of {len(SEEDS)}")
    print(f"movement_primitives: {mp_version}")
    print(f"{'path':18} {'rate':>7} {'noise':>6} {'ours':>9} {'mov_prim':>9} {'classic':>9}")
    for r in rows:
        print(
            f"{r['path']:18} {r['rate_hz']:5.0f}Hz {r['noise_mm']:4.1f}mm "
            f"{_cell(r['ours_max_mm'])} {_cell(r['movement_primitives_max_mm'])} "
            f"{_cell(r['classic_max_mm'])}"
        )
    print(f"clean: ours / classic <= {ratio:.3f} (goal <= {CLEAN_FACTOR})")
    print("goals met" if not failures else "GOALS NOT MET:\n  " + "\n  ".join(failures))
    return figures
