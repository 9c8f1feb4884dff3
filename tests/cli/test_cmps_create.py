"""``cmpdb cmps create`` end to end against the real service: recorded files in, a CMP with
its fit report out; a bad file is named with its line, and nothing is stored."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from server.client import CmpdbClient
from tests.cli.conftest import Remote, failed_cleanly
from tests.utils import demonstration_body

NOISE_M = 5e-4  # 0.5 mm rms per axis, what a motion-capture system or tracker gives
RATE_HZ = 250.0


def _recording(path: Path, *, seed: int, noise_m: float, scale: float = 1.0) -> Path:
    """A 2 s reach of 10 cm from coman_arm's home sampled at 250 Hz, with Gaussian noise,
    written as a tracker would (a comment, a header t,x,y,z), positions times ``scale``."""
    demo = demonstration_body(n_samples=int(2.0 * RATE_HZ) + 1, duration_s=2.0)
    rng = np.random.default_rng(seed)
    xyz = np.array(demo["positions"]) + rng.normal(0.0, noise_m, (len(demo["times"]), 3))
    samples = np.column_stack([demo["times"], xyz * scale]).tolist()
    lines = [",".join(repr(v) for v in sample) for sample in samples]
    path.write_text("# tracker export, 250 Hz\nt,x,y,z\n" + "\n".join(lines) + "\n")
    return path


def _count(remote: Remote) -> int:
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        return client.list_cmps(limit=500).count


def _create(remote: Remote, *args: str):
    base = ("cmps", "create", "--robot", "coman_arm", "--query", "0.1,0")
    return remote.run(*base, "--query-space", "goal_offset", *args)


def test_a_noisy_recording_reports_its_noise(remote: Remote, tmp_path: Path) -> None:
    path = _recording(tmp_path / "noisy.csv", seed=22, noise_m=NOISE_M)
    result = _create(remote, "--name", "noisy", "--demo", str(path), "--json")
    assert result.exit_code == 0, result.output
    cmp = json.loads(result.stdout)
    fit = cmp["fit"]
    assert (fit["smoothing"], fit["n_demonstrations"], fit["n_samples"]) == ("auto", 1, 501)
    # The noise the stored fit assumed is the recording's: 0.5 mm, within 10 %.
    assert abs(fit["noise_rms_m"] - NOISE_M) < 0.1 * NOISE_M, fit
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        assert client.get_cmp(cmp["id"]).fit.model_dump() == fit  # stored with the CMP


def test_the_table_shows_residual_noise_and_spread_in_mm(remote: Remote, tmp_path: Path) -> None:
    a = _recording(tmp_path / "a.csv", seed=1, noise_m=NOISE_M, scale=1e3)
    b = _recording(tmp_path / "b.csv", seed=2, noise_m=NOISE_M, scale=1e3)
    args = ("--name", "two in mm", "--demo", str(a), "--demo", str(b), "--units", "mm")
    result = _create(remote, *args, "--smoothing", "0.05", "--n-basis", "20")
    assert result.exit_code == 0, result.output
    match = re.search(r"created CMP (\d+) \('two in mm'\)", result.output)
    assert match, result.output
    assert "fit 0.05, 2 demonstration(s), 1002 samples: residual rms" in result.output
    assert re.search(r"noise \d\.\d{3} mm rms", result.output), result.output
    # One row per file: its spread from the fitted path in mm (piped: tab-separated).
    rows = [line.split("\t") for line in result.output.splitlines() if str(a) in line]
    assert len(rows) == 1 and rows[0][0] == "1" and float(rows[0][3]) < 1.0, result.output
    shown = remote.run("cmps", "show", match.group(1))
    assert "0.05, 2 demonstration(s)" in shown.output, shown.output


def test_a_bad_file_is_named_and_nothing_is_stored(remote: Remote, tmp_path: Path) -> None:
    good = _recording(tmp_path / "good.csv", seed=3, noise_m=NOISE_M)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,0.16,-0.14,-0.21\n0.004,0.16,-0.14\n")
    before = _count(remote)
    result = _create(remote, "--name", "bad", "--demo", str(good), "--demo", str(bad))
    assert failed_cleanly(result), result.output
    said = " ".join(result.output.split())  # rich wraps the error at the console's width
    assert said.startswith("error: nothing was sent:"), said
    # rich may break the line anywhere in the long path: compare without the whitespace
    named = f"{bad}: line 3: 3 values; the header names 4 (t,x,y,z)"
    assert "".join(named.split()) in "".join(said.split()), said
    # What the service refuses stores nothing either: n_basis above the 120 samples.
    few = _recording(tmp_path / "few.csv", seed=4, noise_m=0.0)
    refused = _create(remote, "--name", "x", "--demo", str(few), "--n-basis", "600")
    assert failed_cleanly(refused) and "n_basis" in refused.output, refused.output
    assert _count(remote) == before


def test_bad_options_say_so(remote: Remote, tmp_path: Path) -> None:
    path = _recording(tmp_path / "ok.csv", seed=5, noise_m=NOISE_M)
    for option, value, said in (
        ("--units", "cm", "--units 'cm': use m or mm"),
        ("--smoothing", "smooth", "--smoothing 'smooth': use auto, none or a window"),
    ):
        result = _create(remote, "--name", "x", "--demo", str(path), option, value)
        assert failed_cleanly(result) and said in result.output, result.output
    missing = _create(remote, "--name", "x")
    assert missing.exit_code == 2 and "--demo" in missing.output  # typer: a required option
