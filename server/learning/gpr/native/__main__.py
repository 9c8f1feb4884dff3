"""``python -m server.learning.gpr.native``: build the compiled GPR likelihood now (the install
step's hook). Exits 0 either way: without a compiler fits evaluate numpy, no error.
"""

from __future__ import annotations

import sys

from server.learning.cxx import build_ahead
from server.learning.gpr.native import build

if __name__ == "__main__":
    sys.exit(build_ahead("compiled GPR likelihood", build, "fits run numpy"))
