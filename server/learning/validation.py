"""Checks shared by the value types: finite arrays of a known shape, positive scalars."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from server.learning.errors import InvalidInputError

FloatArray = NDArray[np.float64]


def finite_array(field: str, value: ArrayLike, shape: Sequence[int | None]) -> FloatArray:
    """Return ``value`` as a float64 array of ``shape`` (None = any length), all finite."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"not a numeric array ({exc})") from None
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        want_str = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
        raise InvalidInputError(field, f"expected shape {want_str}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise InvalidInputError(field, "contains NaN or Inf")
    array.setflags(write=False)
    return array


def bounded_array(
    field: str, value: ArrayLike, shape: Sequence[int | None], max_abs: float, unit: str
) -> FloatArray:
    """``finite_array`` whose entries also lie within +-``max_abs`` [``unit``].

    The bounds sit far beyond any physical value and only keep arithmetic on stored values
    (squares, sums, normalisation) from overflowing to Inf and then NaN.
    """
    array = finite_array(field, value, shape)
    if array.size and float(np.abs(array).max()) > max_abs:
        in_unit = f" {unit}" if unit else ""
        raise InvalidInputError(field, f"has a value beyond +-{max_abs:g}{in_unit}")
    return array


def in_range(field: str, value: float, lo: float, hi: float, unit: str) -> float:
    """Return ``value`` as a float, requiring lo < value <= hi [``unit``]."""
    number = float(value)
    if not np.isfinite(number) or not lo < number <= hi:
        in_unit = f" {unit}" if unit else ""
        raise InvalidInputError(field, f"must lie in ({lo:g}, {hi:g}]{in_unit}, got {value!r}")
    return number


def positive(field: str, value: float) -> float:
    """Return ``value`` as a float, requiring a finite value > 0."""
    number = float(value)
    if not np.isfinite(number) or number <= 0.0:
        raise InvalidInputError(field, f"must be a finite number > 0, got {value!r}")
    return number


def finite(field: str, value: float) -> float:
    number = float(value)
    if not np.isfinite(number):
        raise InvalidInputError(field, f"must be finite, got {value!r}")
    return number


def increasing_times(field: str, value: ArrayLike) -> FloatArray:
    """Timestamps [s], strictly increasing. Shape (n,)."""
    times = finite_array(field, value, (None,))
    if times.size < 2:
        raise InvalidInputError(field, f"needs at least 2 samples, got {times.size}")
    if np.any(np.diff(times) <= 0.0):
        index = int(np.argmax(np.diff(times) <= 0.0)) + 1
        raise InvalidInputError(field, f"must be strictly increasing (sample {index})")
    return times
