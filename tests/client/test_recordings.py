"""Demonstrations read from files (server.client.recordings): CSV, NPY, NPZ and JSON, and
every bad file refused with the file, the line (or row, or sample) and what is wrong."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.client.recordings import RecordingError, cmp_body, read_file, read_recordings

#: A 1 s reach of 10 cm along x, 11 samples: t [s], x, y, z [m].
T = np.linspace(0.0, 1.0, 11)
XYZ = np.column_stack([0.16 + 0.1 * T, np.full_like(T, -0.14), np.full_like(T, -0.21)])


def _csv(tmp_path: Path, text: str, name: str = "demo.csv") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _rows(t=T, xyz=XYZ) -> str:
    """One CSV line per sample, each number written in full (repr: read back exactly)."""
    rows = np.column_stack([t, xyz]).tolist()
    return "".join(",".join(repr(v) for v in row) + "\n" for row in rows)


def _same(path: Path, *, units: str = "m", xyz_m=XYZ) -> None:
    (demo,) = read_file(path, units=units)
    assert np.array(demo.times).tobytes() == T.tobytes()  # read back bit for bit
    assert np.allclose(demo.positions, xyz_m, rtol=0.0, atol=1e-15)


def test_csv_with_comments_blank_lines_and_any_column_order(tmp_path: Path) -> None:
    _same(_csv(tmp_path, "t,x,y,z\n" + _rows()))
    rows = np.column_stack([XYZ[:, 0], T, XYZ[:, 2], XYZ[:, 1]]).tolist()
    shuffled = "".join(",".join(repr(v) for v in row) + "\n" for row in rows)
    text = "# exported by a tracker\n\n X , T , Z , Y \n" + shuffled.replace("\n", "\n\n", 3)
    _same(_csv(tmp_path, "\ufeff" + text))  # a byte-order mark, upper case, spaces


def test_csv_in_millimetres(tmp_path: Path) -> None:
    text = "t,x,y,z\n" + _rows(xyz=XYZ * 1e3)
    _same(_csv(tmp_path, text), units="mm")


def test_npy_npz_and_json(tmp_path: Path) -> None:
    np.save(tmp_path / "a.npy", np.column_stack([T, XYZ]))
    _same(tmp_path / "a.npy")
    np.savez(tmp_path / "b.npz", t=T, positions=XYZ)
    _same(tmp_path / "b.npz")
    np.savez(tmp_path / "c.npz", t=T, x=XYZ[:, 0], y=XYZ[:, 1], z=XYZ[:, 2])
    _same(tmp_path / "c.npz")
    one = {"times": T.tolist(), "positions": XYZ.tolist()}
    (tmp_path / "d.json").write_text(json.dumps(one))
    _same(tmp_path / "d.json")
    (tmp_path / "e.json").write_text(json.dumps([one, one]))
    assert len(read_file(tmp_path / "e.json")) == 2


def test_read_recordings_keeps_the_order_and_builds_the_body(tmp_path: Path) -> None:
    slow = _csv(tmp_path, "t,x,y,z\n" + _rows(t=2 * T), "slow.csv")
    fast = _csv(tmp_path, "t,x,y,z\n" + _rows(), "fast.csv")
    demos = read_recordings([slow, fast])
    assert [d.times[-1] for d in demos] == [2.0, 1.0]
    body = cmp_body("coman_arm", "reach", (0.1, 0.0), demos, smoothing=None, n_basis=20)
    assert set(body) == {"robot", "name", "query", "demonstrations", "n_basis"}
    assert body["demonstrations"][1] == {"times": T.tolist(), "positions": XYZ.tolist()}


_GOOD_ROWS = _rows()


@pytest.mark.parametrize(
    ("text", "where", "what"),
    [
        ("time,x,y,z\n" + _GOOD_ROWS, "line 1", "missing t; unknown 'time'"),
        ("t,x,y,z,qw\n" + _GOOD_ROWS, "line 1", "unknown 'qw'"),
        ("t,x,y\n" + _GOOD_ROWS, "line 1", "missing z"),
        ("t,x,x,z\n" + _GOOD_ROWS, "line 1", "missing y; repeated x"),
        ("t;x;y;z\n" + _GOOD_ROWS, "line 1", "values are separated by commas"),
        (_GOOD_ROWS, "line 1", "this line holds numbers, not names"),
        ("t,x,y,z\n0,0.16,-0.14\n", "line 2", "3 values; the header names 4 (t,x,y,z)"),
        ("t,x,y,z\n0,0.16,-0.14,-0.21,9\n", "line 2", "5 values; the header names 4"),
        ("# a note\nt,x,y,z\n0,0.16,abc,-0.21\n", "line 3, column y", "'abc' is not a number"),
        ("t,x,y,z\n0,0.16,,-0.21\n", "line 2, column y", "empty"),
        ("t,x,y,z\n0,nan,-0.14,-0.21\n", "line 2, column x", "'nan' is not a finite number"),
        (
            "t,x,y,z\n0,0.16,-0.14,-0.21\n\n0.5,0.17,-0.14,-0.21\n0.5,0.18,-0.14,-0.21\n",
            "line 5",
            "t = 0.5 s does not come after the sample before it (0.5 s, line 4)",
        ),
        ("", "", "empty: no header line t,x,y,z"),
        ("# only a note\n\n", "", "empty: no header line t,x,y,z"),
        ("t,x,y,z\n", "", "empty: no samples after the header"),
        ("t,x,y,z\n0,0,0,0\n1,0,0,0\n", "", "2 samples; a demonstration has 3 to 100000"),
    ],
)
def test_a_bad_csv_names_the_file_the_line_and_the_problem(
    tmp_path: Path, text: str, where: str, what: str
) -> None:
    path = _csv(tmp_path, text, "bad.csv")
    with pytest.raises(RecordingError) as info:
        read_file(path)
    (problem,) = info.value.problems
    prefix = f"{path}: {where}: " if where else f"{path}: "
    assert problem.startswith(prefix), problem
    assert what in problem, problem


def _bad_arrays(tmp_path: Path) -> list[tuple[Path, str]]:
    cases = []
    np.save(tmp_path / "shape.npy", XYZ)
    cases.append((tmp_path / "shape.npy", "must have shape (n, 4), got (11, 3)"))
    np.save(tmp_path / "text.npy", np.array([["0", "1", "2", "3"]] * 4))
    cases.append((tmp_path / "text.npy", "holds <U1 values, not real numbers"))
    nan = np.column_stack([T, XYZ])
    nan[4, 2] = np.nan
    np.save(tmp_path / "nan.npy", nan)
    cases.append((tmp_path / "nan.npy", "row 5: y is nan (NaN or Inf)"))
    back = np.column_stack([T, XYZ])
    back[6, 0] = back[5, 0]
    np.save(tmp_path / "back.npy", back)
    cases.append((tmp_path / "back.npy", "row 7: t = 0.5 s does not come after"))
    np.save(tmp_path / "empty.npy", np.zeros((0, 4)))
    cases.append((tmp_path / "empty.npy", "empty: no samples"))
    np.savez(tmp_path / "names.npz", time=T, positions=XYZ)
    cases.append((tmp_path / "names.npz", "expected arrays t and positions, or t, x, y and z"))
    np.savez(tmp_path / "extra.npz", t=T, positions=XYZ, q=XYZ)
    cases.append((tmp_path / "extra.npz", "found positions, q, t"))
    np.savez(tmp_path / "short.npz", t=T, positions=XYZ[:5])
    cases.append((tmp_path / "short.npz", "positions must have shape (11, 3), got (5, 3)"))
    (tmp_path / "npz.npy").write_bytes((tmp_path / "short.npz").read_bytes())
    cases.append((tmp_path / "npz.npy", "not a NumPy .npy array"))
    (tmp_path / "syntax.json").write_text('{"times": [0, 1, 2],\n "positions": [0, }')
    cases.append((tmp_path / "syntax.json", "line 2, column 19: not JSON"))
    (tmp_path / "keys.json").write_text(json.dumps({"t": [0, 1], "positions": []}))
    cases.append((tmp_path / "keys.json", 'expected {"times": [...]'))
    lengths = [{"times": T.tolist(), "positions": XYZ[:4].tolist()}]
    (tmp_path / "lengths.json").write_text(json.dumps(lengths))
    cases.append((tmp_path / "lengths.json", "demonstration 1: 11 times but 4 positions"))
    (tmp_path / "nan.json").write_text(
        '{"times": [0, 1, 2], "positions": [[0,0,0],[0,NaN,0],[0,0,0]]}'
    )
    cases.append((tmp_path / "nan.json", "sample 2: y is nan (NaN or Inf)"))
    (tmp_path / "notes.txt").write_text("t,x,y,z\n")
    cases.append((tmp_path / "notes.txt", "unknown format '.txt'"))
    cases.append((tmp_path / "missing.csv", "cannot read it (No such file or directory)"))
    (tmp_path / "binary.csv").write_bytes(b"t,x,y,z\n\xff\xfe\x00")
    cases.append((tmp_path / "binary.csv", "not UTF-8 text (byte 8)"))
    return cases


def test_bad_arrays_and_json_name_the_file_and_the_problem(tmp_path: Path) -> None:
    cases = _bad_arrays(tmp_path)
    for path, what in cases:
        with pytest.raises(RecordingError) as info:
            read_file(path)
        (problem,) = info.value.problems
        assert problem.startswith(f"{path}: ") and what in problem, (path, problem)
    # Every bad file is reported at once, a good one among them changes nothing.
    good = _csv(tmp_path, "t,x,y,z\n" + _GOOD_ROWS)
    with pytest.raises(RecordingError) as info:
        read_recordings([good, *(path for path, _ in cases)])
    assert len(info.value.problems) == len(cases)


def test_units_are_m_or_mm(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="units must be one of m, mm"):
        read_recordings([_csv(tmp_path, "t,x,y,z\n" + _GOOD_ROWS)], units="cm")
