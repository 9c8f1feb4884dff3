"""``python -m server.learning.native``: build the core now (the install step's hook).

Exits 0 either way: without a compiler the engine runs its numpy loop, which is no error.
"""

from __future__ import annotations

import sys

from server.learning.native import NativeUnavailableError, build


def main() -> int:
    try:
        print(f"native CMP loop: {build()}")
    except NativeUnavailableError as exc:
        print(f"native CMP loop not built (the exact engine runs numpy): {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
