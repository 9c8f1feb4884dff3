"""The file formats of ``server.client.recordings``: each reader gives the (times [s],
positions [file units], where) of every demonstration in a file, or raises BadFileError
saying where and what is wrong."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

COLUMNS = ("t", "x", "y", "z")
FloatArray = NDArray[np.float64]
#: Where sample i (from 0) of a file is, for a message: "line 12", "row 3", "sample 7".
Where = Callable[[int], str]
#: One demonstration as read: times Shape (n,), positions Shape (n, 3), where each sample is.
Read = tuple[FloatArray, FloatArray, Where]


class BadFileError(Exception):
    """What is wrong with the file being read, and where (the caller adds the file)."""

    def __init__(self, where: str, what: str) -> None:
        super().__init__(f"{where}: {what}" if where else what)


def read_csv(path: Path) -> list[Read]:
    """A header naming t,x,y,z (any order, any case), one sample per line; blank lines and
    ``#`` comments skipped. Where: the file's line."""
    text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark is no text
    header: list[str] | None = None
    rows: list[list[float]] = []
    line_of: list[int] = []  # the file line of each sample
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [cell.strip() for cell in stripped.split(",")]
        if header is None:
            header = _header(cells, number)
            continue
        if len(cells) != len(COLUMNS):
            raise BadFileError(
                f"line {number}",
                f"{len(cells)} values; the header names {len(COLUMNS)} ({','.join(header)})",
            )
        row = {
            name: _number(cell, f"line {number}, column {name}")
            for name, cell in zip(header, cells, strict=True)
        }
        rows.append([row[name] for name in COLUMNS])
        line_of.append(number)
    if header is None:
        raise BadFileError("", "empty: no header line t,x,y,z")
    if not rows:
        raise BadFileError("", "empty: no samples after the header")
    data = np.array(rows, dtype=np.float64)
    return [(data[:, 0], data[:, 1:], lambda i: f"line {line_of[i]}")]


def _header(cells: list[str], number: int) -> list[str]:
    names = [cell.lower() for cell in cells]
    if len(names) == len(COLUMNS) and sorted(names) == sorted(COLUMNS):
        return names
    wanted = "the header must name the columns t,x,y,z (any order)"
    if all(_is_number(cell) for cell in cells):
        raise BadFileError(f"line {number}", f"{wanted}: this line holds numbers, not names")
    missing = [name for name in COLUMNS if name not in names]
    unknown = [cell for cell, name in zip(cells, names, strict=True) if name not in COLUMNS]
    repeated = sorted({name for name in names if name in COLUMNS and names.count(name) > 1})
    why = [
        *([f"missing {', '.join(missing)}"] if missing else []),
        *([f"unknown {', '.join(repr(c) for c in unknown)}"] if unknown else []),
        *([f"repeated {', '.join(repeated)}"] if repeated else []),
    ]
    if len(cells) == 1 and any(sep in cells[0] for sep in ";\t "):
        why.append("values are separated by commas")
    raise BadFileError(f"line {number}", f"{wanted}, got {','.join(cells)!r}: {'; '.join(why)}")


def _number(cell: str, where: str) -> float:
    if not cell:
        raise BadFileError(where, "empty")
    try:
        value = float(cell)
    except ValueError:
        raise BadFileError(where, f"{cell!r} is not a number") from None
    if not math.isfinite(value):
        raise BadFileError(where, f"{cell!r} is not a finite number")
    return value


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _array(value: Any, name: str, shape: tuple[int | None, ...]) -> FloatArray:
    """A numeric array of ``shape`` (None: any length) as float64."""
    array = np.asarray(value)
    if array.dtype.kind not in "iuf":  # bool, complex, text and objects are no samples
        raise BadFileError("", f"{name} holds {array.dtype} values, not real numbers")
    want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
    if array.ndim != len(shape) or any(
        s is not None and got != s for got, s in zip(array.shape, shape, strict=True)
    ):
        raise BadFileError("", f"{name} must have shape {want}, got {array.shape}")
    return array.astype(np.float64)


def _row(i: int) -> str:
    return f"row {i + 1}"


def read_npy(path: Path) -> list[Read]:
    """One (n, 4) array, columns t, x, y, z. Where: the row, from 1."""
    try:
        loaded = np.load(path, allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise BadFileError("", f"not a NumPy .npy array ({exc})") from None
    if not isinstance(loaded, np.ndarray):
        raise BadFileError("", "not a NumPy .npy array (an archive? name it .npz)")
    data = _array(loaded, "the array (columns t, x, y, z)", (None, 4))
    return [(data[:, 0], data[:, 1:], _row)]


def read_npz(path: Path) -> list[Read]:
    """Arrays t and positions (n, 3), or t, x, y and z; no others. Where: the row, from 1."""
    try:
        archive = np.load(path, allow_pickle=False)
    except (ValueError, EOFError) as exc:
        raise BadFileError("", f"not a NumPy .npz archive ({exc})") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise BadFileError("", "not a NumPy .npz archive (one array? name it .npy)")
    with archive:
        names = set(archive.files)
        if names == {"t", "positions"}:
            t = _array(archive["t"], "t", (None,))
            xyz = _array(archive["positions"], "positions", (t.size, 3))
        elif names == set(COLUMNS):
            t = _array(archive["t"], "t", (None,))
            xyz = np.column_stack([_array(archive[a], a, (t.size,)) for a in COLUMNS[1:]])
        else:
            found = ", ".join(sorted(names)) or "none"
            raise BadFileError(
                "", f"expected arrays t and positions, or t, x, y and z; found {found}"
            )
    return [(t, xyz, _row)]


def read_json(path: Path) -> list[Read]:
    """{"times", "positions"} or a list of them. Where: the demonstration and sample, from 1."""
    try:
        document = json.loads(path.read_text(encoding="utf-8-sig"))
    except json.JSONDecodeError as exc:
        raise BadFileError(
            f"line {exc.lineno}, column {exc.colno}", f"not JSON ({exc.msg})"
        ) from None
    items = document if isinstance(document, list) else [document]
    if not items:
        raise BadFileError("", "empty: a list of no demonstrations")
    read: list[Read] = []
    for i, item in enumerate(items):
        at = f"demonstration {i + 1}, " if isinstance(document, list) else ""
        form = 'expected {"times": [...], "positions": [[x, y, z], ...]}'
        if not isinstance(item, dict) or set(item) != {"times", "positions"}:
            keys = f" (keys {', '.join(map(str, item))})" if isinstance(item, dict) else ""
            raise BadFileError(at.removesuffix(", "), f"{form}{keys}")
        times, positions = item["times"], item["positions"]
        if not _numbers(times) or not (
            isinstance(positions, list)
            and all(isinstance(p, list) and len(p) == 3 and _numbers(p) for p in positions)
        ):
            raise BadFileError(at.removesuffix(", "), f"{form}, of numbers")
        if len(times) != len(positions):
            raise BadFileError(
                at.removesuffix(", "), f"{len(times)} times but {len(positions)} positions"
            )
        t = np.array(times, dtype=np.float64)
        xyz = np.array(positions, dtype=np.float64).reshape(-1, 3)
        read.append((t, xyz, _samples_of(at)))
    return read


def _samples_of(at: str) -> Where:
    return lambda k: f"{at}sample {k + 1}"


def _numbers(values: Any) -> bool:
    return isinstance(values, list) and all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in values
    )
