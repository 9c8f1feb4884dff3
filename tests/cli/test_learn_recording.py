"""Issue 22's "done when": a recording with sensor noise that starts 5 cm from home is stored
with ``cmpdb cmps create`` and learned with ``cmpdb learn --cmp``, through the CLI against the
real service and database."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from server.client import CmpdbClient
from server.learning.learner import LearningConfig
from server.learning.robots import load_robot
from tests.cli.conftest import Remote
from tests.utils import min_jerk

NOISE_M = 5e-4  # rms per axis
RATE_HZ = 250.0
DURATION_S = 2.0
#: 5 cm from the home end effector (sideways), then 10 cm forward and 5 cm up.
START_FROM_HOME_M = np.array([0.0, -0.05, 0.0])
OFFSET_M = np.array([0.1, 0.0, 0.05])


def _recording(path: Path, home_m: np.ndarray) -> Path:
    times = np.arange(0.0, DURATION_S + 0.5 / RATE_HZ, 1.0 / RATE_HZ)
    start = home_m + START_FROM_HOME_M
    clean = min_jerk(times, DURATION_S, start, start + OFFSET_M)
    noisy = clean + np.random.default_rng(22).normal(0.0, NOISE_M, clean.shape)
    rows = [",".join(f"{v:.6f}" for v in sample) for sample in np.column_stack([times, noisy])]
    path.write_text("# hand-held tracker, 250 Hz\nt,x,y,z\n" + "\n".join(rows) + "\n")
    return path


@pytest.mark.slow
def test_a_noisy_recording_away_from_home_is_created_and_learned(
    remote: Remote, tmp_path: Path
) -> None:
    robot = load_robot("coman_arm")
    home = robot.home_ee_position_m()
    csv = _recording(tmp_path / "away.csv", home)
    created = remote.run(
        "cmps", "create", "--robot", "coman_arm", "--name", "recorded away from home",
        "--query", "0.1,0", "--query-space", "goal_offset", "--demo", str(csv), "--json",
    )  # fmt: skip
    assert created.exit_code == 0, created.output
    cmp = json.loads(created.stdout)
    # Its start is the recording's (fitted), 5 cm from home, not home.
    start = np.array(cmp["dmp"]["y0"])
    assert np.linalg.norm(start - (home + START_FROM_HOME_M)) < 2e-3
    assert np.linalg.norm(start - home) == pytest.approx(0.05, abs=2e-3)
    assert abs(cmp["fit"]["noise_rms_m"] - NOISE_M) < 0.15 * NOISE_M
    # Every execution starts at the IK posture of that start, stored with the CMP.
    assert cmp["start_qpos"] is not None
    assert np.abs(np.array(cmp["start_qpos"]) - robot.home_qpos).max() > 0.01  # rad

    learned = remote.run("learn", "--cmp", str(cmp["id"]), "--watch", "--json")
    assert learned.exit_code == 0, learned.output  # 1 unless the job succeeded
    job = json.loads(learned.stdout)
    assert job["status"] == "succeeded", job
    with CmpdbClient(remote.base_url, api_key=remote.key) as client:
        executions = client.list_iterations(job["id"]).data
    final = executions[-1]
    assert final.e_p == pytest.approx(job["e_p"][-1])
    # e_c is the default, 1 mm mean error over the movement's L steps: e_c = L * 1 mm, with
    # L = e_p / mean error (2 s at coman_arm's 1 ms step: 2000).
    steps = final.e_p / final.mean_error_m
    assert steps == pytest.approx(DURATION_S / robot.timestep_s, abs=2)
    e_c = steps * LearningConfig().mean_error_m
    assert final.e_p < e_c  # measured: 1.49 m against 2.0 m, in 3 executions
    assert executions[0].e_p > 2 * e_c  # it had something to learn (measured 8.9 m)
