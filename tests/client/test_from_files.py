"""``create_cmp_from_files`` (sync and async) against the real service: recorded files in,
one CMP fitted to them all out; a bad file is reported and nothing is sent."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest

from db.models import Role
from server.client import AsyncCmpdbClient, CmpdbClient, RecordingError
from tests.client.conftest import Service
from tests.utils import demonstration_body

HOME_MM = np.array([159.6, -138.7, -206.2])  # coman_arm's home end effector
UP_2_MM = np.array([0.0, 0.0, 2.0])


def _csv_mm(path: Path, *, duration_s: float, lift_mm: float = 0.0) -> Path:
    """A 10 cm reach from home in millimetres, at 100 Hz, raised by ``lift_mm`` in z."""
    demo = demonstration_body(n_samples=int(100 * duration_s) + 1, duration_s=duration_s)
    xyz_mm = np.array(demo["positions"]) * 1e3 + [0.0, 0.0, lift_mm]
    samples = np.column_stack([demo["times"], xyz_mm]).tolist()
    rows = [",".join(repr(v) for v in sample) for sample in samples]
    path.write_text("# recorded in mm\nt,x,y,z\n" + "\n".join(rows) + "\n")
    return path


def test_create_cmp_from_files(client: CmpdbClient, tmp_path: Path) -> None:
    files = [
        _csv_mm(tmp_path / "a.csv", duration_s=1.0),
        _csv_mm(tmp_path / "b.csv", duration_s=1.2, lift_mm=4.0),
    ]
    cmp = client.create_cmp_from_files(
        "coman_arm", "from files", (0.1, 0.0), files, query_space="goal_offset", units="mm"
    )
    assert cmp.fit is not None and cmp.fit.n_demonstrations == 2
    assert cmp.fit.durations_s == pytest.approx([1.0, 1.2], abs=1e-12)
    # Millimetres read as such: the DMP starts at home, between the two (2 mm up), within 0.1 mm.
    assert np.abs(np.array(cmp.dmp.y0) * 1e3 - (HOME_MM + UP_2_MM)).max() < 0.1
    assert cmp.fit.spread_mean_m == pytest.approx([2e-3, 2e-3], abs=2e-4)  # half the 4 mm


def test_a_bad_file_sends_nothing(client: CmpdbClient, tmp_path: Path) -> None:
    good = _csv_mm(tmp_path / "good.csv", duration_s=1.0)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,1,2,3\n0.1,1,two,3\n0.2,1,2,3\n")
    before = client.list_cmps(limit=500).count
    with pytest.raises(RecordingError) as info:
        client.create_cmp_from_files("coman_arm", "bad", (0.1, 0.0), [good, bad], units="mm")
    assert info.value.problems == [f"{bad}: line 3, column y: 'two' is not a number"]
    assert client.list_cmps(limit=500).count == before


def test_async_create_cmp_from_files(service: Service, tmp_path: Path) -> None:
    path = _csv_mm(tmp_path / "one.csv", duration_s=1.0)

    async def scenario() -> None:
        async with AsyncCmpdbClient(service.base_url, api_key=service.keys[Role.ADMIN]) as aio:
            cmp = await aio.create_cmp_from_files(
                "coman_arm", "async file", [0.1, 0.0], [path], units="mm", smoothing=0.05
            )
            assert cmp.fit is not None and cmp.fit.smoothing == 0.05
            assert cmp.query_space == "custom"  # the service's default

    asyncio.run(scenario())
