"""Demonstrations read from files, for ``create_cmp_from_files`` and ``cmpdb cmps create``.

The format follows the file's extension; times are in seconds, positions in metres (or
millimetres with ``units="mm"``, in every format), end effector in the robot's base frame:

- ``.csv``: a header line naming the columns ``t,x,y,z`` (in any order, each once, any
  case), then one sample per line. Blank lines and lines whose first character (after
  spaces) is ``#`` are skipped anywhere: recorders write notes above their data.
- ``.npy``: one array of shape (n, 4), columns t, x, y, z.
- ``.npz``: arrays ``t`` (n,) and ``positions`` (n, 3), or ``t``, ``x``, ``y``, ``z`` (n,)
  each; no others.
- ``.json``: the API's form, ``{"times": [...], "positions": [[x, y, z], ...]}``, or a list
  of such objects (several demonstrations in one file).

Every sample is checked as the service checks it (finite numbers, strictly increasing
times, 3 to MAX_SAMPLES samples): a bad file raises RecordingError naming the file, where
(the CSV line, the array row or the JSON sample, counted from 1) and what is wrong, before
anything is sent.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from server.api.schemas.cmps import (
    MAX_DEMONSTRATIONS,
    MAX_SAMPLES,
    MAX_TOTAL_SAMPLES,
    Demonstration,
)
from server.client.recording_formats import (
    COLUMNS,
    BadFileError,
    FloatArray,
    Where,
    read_csv,
    read_json,
    read_npy,
    read_npz,
)

#: Metres per unit of the positions in a file.
UNITS = {"m": 1.0, "mm": 1e-3}
FORMATS = (".csv", ".npy", ".npz", ".json")
MIN_SAMPLES = 3  # the fit's second-order differences need three (server.learning.dmp)


class RecordingError(ValueError):
    """Files that hold no valid demonstration: one line per problem, each
    ``FILE: WHERE: WHAT`` (``problems``)."""

    def __init__(self, problems: Sequence[str]) -> None:
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def read_recordings(paths: Iterable[str | Path], *, units: str = "m") -> list[Demonstration]:
    """The demonstrations of every file, in order. Each file is read and checked before
    any is returned: RecordingError lists every bad file (and the count and total bounds
    of one CMP: MAX_DEMONSTRATIONS, MAX_TOTAL_SAMPLES)."""
    return [demo for _path, demo in read_sourced(paths, units=units)]


def read_sourced(
    paths: Iterable[str | Path], *, units: str = "m"
) -> list[tuple[Path, Demonstration]]:
    """``read_recordings`` with the file of each demonstration (a JSON file may hold several)."""
    if units not in UNITS:
        raise ValueError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    demos: list[tuple[Path, Demonstration]] = []
    problems: list[str] = []
    files = [Path(path) for path in paths]
    if not files:
        raise RecordingError(["no demonstration files given"])
    for path in files:
        try:
            demos.extend((path, demo) for demo in read_file(path, units=units))
        except RecordingError as exc:
            problems.extend(exc.problems)
    if problems:
        raise RecordingError(problems)
    total = sum(len(demo.times) for _path, demo in demos)
    if len(demos) > MAX_DEMONSTRATIONS:
        problems.append(f"{len(demos)} demonstrations in all; one CMP takes {MAX_DEMONSTRATIONS}")
    if total > MAX_TOTAL_SAMPLES:
        problems.append(f"{total} samples in all; one CMP takes {MAX_TOTAL_SAMPLES}")
    if problems:
        raise RecordingError(problems)
    return demos


def read_file(path: str | Path, *, units: str = "m") -> list[Demonstration]:
    """The demonstration(s) of one file; RecordingError names the file and the problem."""
    path = Path(path)
    scale = UNITS[units]
    readers = {".csv": read_csv, ".npy": read_npy, ".npz": read_npz, ".json": read_json}
    reader = readers.get(path.suffix.lower())
    try:
        if reader is None:
            raise BadFileError(
                "", f"unknown format {path.suffix or '(no extension)'!r}: use {FORMATS}"
            )
        return [_checked(t, xyz * scale, where) for t, xyz, where in reader(path)]
    except BadFileError as exc:
        raise RecordingError([f"{path}: {exc}"]) from None
    except UnicodeDecodeError as exc:
        raise RecordingError([f"{path}: not UTF-8 text (byte {exc.start})"]) from None
    except OSError as exc:
        raise RecordingError([f"{path}: cannot read it ({exc.strerror or exc})"]) from None


def _checked(t: FloatArray, xyz: FloatArray, where: Where) -> Demonstration:
    """Times [s] Shape (n,) and positions [m] Shape (n, 3) as the service will check them."""
    n = t.size
    if n == 0:
        raise BadFileError("", "empty: no samples")
    if not MIN_SAMPLES <= n <= MAX_SAMPLES:
        raise BadFileError("", f"{n} samples; a demonstration has {MIN_SAMPLES} to {MAX_SAMPLES}")
    finite = np.isfinite(np.column_stack([t, xyz]))
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        value = float(np.column_stack([t, xyz])[row, col])
        raise BadFileError(where(int(row)), f"{COLUMNS[col]} is {value} (NaN or Inf)")
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0)) + 1
        raise BadFileError(
            where(i),
            f"t = {t[i]:.9g} s does not come after the sample before it ({t[i - 1]:.9g} s, "
            f"{where(i - 1)}): times must increase strictly",
        )
    return Demonstration(times=t.tolist(), positions=xyz.tolist())


def cmp_body(
    robot: str,
    name: str,
    query: Sequence[float],
    demonstrations: Sequence[Demonstration],
    **options: Any,
) -> dict[str, Any]:
    """The POST /cmps body of ``demonstrations``; ``options`` (query_space, smoothing,
    n_basis, metadata) left out where None, so that the service's defaults apply."""
    body: dict[str, Any] = {
        "robot": robot,
        "name": name,
        "query": list(query),
        "demonstrations": [demo.model_dump() for demo in demonstrations],
    }
    return {**body, **{key: value for key, value in options.items() if value is not None}}
