"""``python -m cmpdb.runtime.native``: build the runtime's compiled step now (the install step's
hook).

Exits 0 either way: without a compiler CmpRuntime steps in numpy, which is no error.
"""

from __future__ import annotations

import sys

from cmpdb.runtime.native import NativeUnavailableError, build


def main() -> int:
    try:
        print(f"compiled runtime step: {build()}")
    except NativeUnavailableError as exc:
        print(f"compiled runtime step not built (CmpRuntime runs numpy): {exc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
