"""``python -m cmpdb.runtime.native``: build the runtime's compiled step now (the install step's
hook). Exits 0 either way: without a compiler CmpRuntime steps in numpy, which is no error.
"""

from __future__ import annotations

import sys

from cmpdb.runtime.native import build
from server.learning.cxx import build_ahead

if __name__ == "__main__":
    sys.exit(build_ahead("compiled runtime step", build, "CmpRuntime runs numpy"))
