"""Run every benchmark suite and merge the figures into bench/results/latest.json.

Keys that a suite does not produce are kept from the previous file, so one suite can be
rerun alone: ``python -m bench simulation``.
"""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results" / "latest.json"
#: Suite modules under bench/, each with ``run() -> dict[str, float]``.
SUITES: list[str] = [
    "simulation",
    "dmp_fit",
    "learning_matrix",
    "workspace",
    "runtime",
    "gpr",
    "gpr_gil",
    "gpr_likelihood",
    "api",
    "gpr_http",
    "viewer",
    "jobs",
    "load",
    "team_load",
    "expand200",
    "report",
]


def main(argv: list[str]) -> int:
    chosen = argv or SUITES
    figures = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    for name in chosen:
        module = importlib.import_module(f"bench.{name}")
        started = time.perf_counter()
        result = module.run()
        print(f"{name}: {json.dumps(result, indent=2)} ({time.perf_counter() - started:.1f} s)")
        figures.update(result)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    figures["_meta"] = {
        "python": platform.python_version(),
        "machine": platform.machine(),
        "suites_run": chosen,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    RESULTS.write_text(json.dumps(figures, indent=2, sort_keys=True) + "\n")
    print(f"wrote {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
