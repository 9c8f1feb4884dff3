"""``python -m server.learning.gpr.native``: build the compiled GPR likelihood now (the install
step's hook).

Exits 0 either way: without a compiler fits evaluate numpy's ``SharedLikelihood``, no error.
"""

from __future__ import annotations

import sys

from server.learning.gpr.native import NativeUnavailableError, build


def main() -> int:
    try:
        print(f"compiled GPR likelihood: {build()}")
    except NativeUnavailableError as exc:
        print(f"compiled GPR likelihood not built (fits run numpy): {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
