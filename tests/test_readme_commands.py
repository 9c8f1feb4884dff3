"""The local example commands of docs/learning.md (the README links to it) run as shown: each
``cmpdb`` line of its ``sh`` blocks (outside a "Team deployment" section, which needs Docker
and tests/deploy checks) is run from an empty folder through the installed ``cmpdb`` script,
and must exit 0 and write its ``--out`` folder's JSON."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

PAGE = Path(__file__).resolve().parents[1] / "docs" / "learning.md"
CMPDB = Path(sys.executable).with_name("cmpdb")


def readme_commands() -> list[list[str]]:
    text = PAGE.read_text()
    text = re.sub(r"^## Team deployment\n.*?(?=^## |\Z)", "", text, flags=re.M | re.S)
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, re.S):
        for line in block.splitlines():
            argv = shlex.split(line, comments=True)
            if argv and Path(argv[0]).name == "cmpdb":
                commands.append(argv[1:])
    return commands


def test_the_readme_shows_local_commands() -> None:
    shown = [argv[:2] for argv in readme_commands()]
    assert ["learn", "--robot"] in shown and ["reproduce", "reach"] in shown, shown


@pytest.mark.slow
@pytest.mark.parametrize("argv", readme_commands(), ids=" ".join)
def test_readme_command_runs_as_shown(argv: list[str], tmp_path: Path) -> None:
    env = dict(os.environ)
    if "MENAGERIE_ROOT" in env:  # make test exports a relative-to-checkout absolute path
        env["MENAGERIE_ROOT"] = str(Path(env["MENAGERIE_ROOT"]).resolve())
    done = subprocess.run(
        [str(CMPDB), *argv], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stdout + done.stderr
    if "--out" in argv:
        out = tmp_path / argv[argv.index("--out") + 1]
        assert list(out.glob("*.json")), f"{out} holds no JSON: {sorted(out.iterdir())}"
