"""``python -m server.learning.native``: build the core now (the install step's hook).

Exits 0 either way: without a compiler the engine runs its numpy loop, which is no error.
"""

from __future__ import annotations

import sys

from server.learning.cxx import build_ahead
from server.learning.native import build

if __name__ == "__main__":
    sys.exit(build_ahead("native CMP loop", build, "the exact engine runs numpy"))
