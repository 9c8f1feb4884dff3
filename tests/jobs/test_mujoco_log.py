"""MuJoCo's warnings go to the service's log, never to a MUJOCO_LOG.TXT in the working
directory (issue 22): in the job runner's worker processes and in the API's."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: One step with a NaN force: MuJoCo warns "Nan, Inf or huge value in QACC" (mjWARN_BADQACC).
_SCRIPT = """
import sys
import numpy as np
import mujoco

mode = sys.argv[1]
if mode == "worker":  # what the embedded runner's processes start with
    from server.jobs.worker_process import configure_worker
    configure_worker(0, "INFO", False)
elif mode == "api":  # the API process: its first robot loads MuJoCo (no log config)
    import logging
    from server.api.catalog import RobotCatalog
    logging.basicConfig(format="%(levelname)s %(name)s [req=- job=-] %(message)s")
    RobotCatalog().registry
model = mujoco.MjModel.from_xml_string(
    '<mujoco><worldbody><body><joint/><geom size=".1"/></body></worldbody></mujoco>'
)
data = mujoco.MjData(model)
data.qfrc_applied[0] = np.nan
mujoco.mj_step(model, data)
assert data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number == 1
"""


def _step(cwd: Path, mode: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _SCRIPT, mode],
        cwd=cwd,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )


def test_mujoco_alone_writes_its_log_file(tmp_path: Path) -> None:
    # The control: without the route, this very step writes the file the service must not.
    _step(tmp_path, "plain")
    assert (tmp_path / "MUJOCO_LOG.TXT").read_text().count("Nan, Inf or huge value in QACC") == 1


@pytest.mark.parametrize("mode", ["worker", "api"])
def test_a_warning_is_a_log_line_not_a_file(tmp_path: Path, mode: str) -> None:
    done = _step(tmp_path, mode)
    assert list(tmp_path.iterdir()) == []  # no MUJOCO_LOG.TXT, nothing else
    lines = [line for line in done.stderr.splitlines() if "Nan, Inf or huge value" in line]
    assert len(lines) == 1, done.stderr
    assert "WARNING mujoco [req=- job=-] Nan, Inf or huge value in QACC at DOF 0." in lines[0]
    assert "Nan, Inf" not in done.stdout  # MuJoCo's own print is gone too
