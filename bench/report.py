"""``cmpdb reproduce all`` end to end: experiments 1-3 on both robots and the report.

Runs the command as a user does (a subprocess of the installed CLI, two worker processes)
into a temporary folder. Keys: ``reproduce_all_s`` (the command's wall time, interpreter
start and the report's files included; goal <= 120 s on the 2-core host),
``reproduce_all_run_s`` (the experiments alone, as the report states it), and
``reproduce_all_failed`` (experiments that raised).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def run() -> dict[str, float]:
    os.environ.setdefault("MENAGERIE_ROOT", str(Path("../shared/menagerie").resolve()))
    cli = Path(sys.executable).with_name("cmpdb")
    with tempfile.TemporaryDirectory(prefix="cmpdb-bench-report-") as tmp:
        started = time.perf_counter()
        done = subprocess.run(
            [str(cli), "reproduce", "all", "--out", tmp], capture_output=True, text=True
        )
        wall_s = time.perf_counter() - started
        if done.returncode not in (0, 1):  # 1: an experiment failed, which the keys say
            raise RuntimeError(f"reproduce all ended {done.returncode}: {done.stdout[-2000:]}")
        data = json.loads((Path(tmp) / "report.json").read_text())
    failed = sum(
        1 for run in data["runs"] for experiment in run["experiments"] if experiment["error"]
    )
    return {
        "reproduce_all_s": wall_s,
        "reproduce_all_run_s": float(data["wall_s"]),
        "reproduce_all_failed": float(failed),
    }
