"""``cmpdb robots add``: register an MJCF file into a database, with clear refusals; the
robot then loads from the database alone (its file deleted)."""

from __future__ import annotations

import shutil
from pathlib import Path

from db.engine import Database
from db.robot_models import DatabaseRobots
from server.learning.robots.bundle import ModelBundle
from tests.cli.conftest import invoke
from tests.robot_models import HOME, write_tiny_arm

HOME_ARG = f"--home={','.join(map(str, HOME))}"


def test_add_prints_what_it_decided_and_the_robot_loads_without_its_file(
    tmp_path: Path,
) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    path = write_tiny_arm(tmp_path / "arm")
    sha256 = ModelBundle.from_file(path).sha256
    args = ["robots", "add", "tiny", "--mjcf", str(path), "--ee-body", "hand", HOME_ARG]
    gains = '{"stiff": {"kd_ns_per_m": 250}}'
    added = invoke(*args, "--gains", gains, "--database-url", url, env={"COLUMNS": "200"})
    assert added.exit_code == 0, added.output
    assert f"registered tiny: 4 DOF, model {sha256[:12]}" in added.output
    assert "position servo" in added.output and "armature" in added.output
    assert "stiff: K_p" in added.output and "K_d 250 N s/m" in added.output
    again = invoke(*args, "--database-url", url)
    assert again.exit_code == 2 and "exists already" in again.output
    shutil.rmtree(tmp_path / "arm")
    database = Database.connect(url)
    try:
        robot = DatabaseRobots(database).load_robot("tiny")
        assert robot.model_sha256 == sha256 and robot.dof == 4
        assert robot.gains["stiff"].kd_ns_per_m == 250.0  # the user's, over the rule's
        assert robot.model.nmesh == 1  # the mesh came from the database
    finally:
        database.close()


def test_refusals_name_the_problem(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'db.sqlite3'}"
    path = str(write_tiny_arm(tmp_path / "arm"))
    cases = {
        ("--mjcf", path, "--ee-body", "paw", HOME_ARG): "no body 'paw'",
        ("--mjcf", path, "--ee-site", "tool"): "no keyframe: give the home posture with --home",
        ("--mjcf", path, "--ee-site", "tool", "--home=1,2"): "needs 4 finite angles",
        ("--ee-site", "tool", HOME_ARG): "give exactly one of --mjcf and --menagerie",
        ("--mjcf", str(tmp_path / "none.xml"), "--ee-site", "tool"): "no such file",
        ("--mjcf", path, "--ee-site", "tool", HOME_ARG, "--gains", "{bad"): "--gains: not JSON",
    }
    for args, message in cases.items():
        refused = invoke("robots", "add", "tiny", *args, "--database-url", url)
        assert refused.exit_code == 2, (args, refused.output)
        assert message in refused.output, (args, refused.output)
        assert "Traceback" not in refused.output
    built_in = invoke("robots", "add", "coman_arm", "--mjcf", path, "--ee-site", "tool")
    assert built_in.exit_code == 2 and "is a built-in robot" in built_in.output
