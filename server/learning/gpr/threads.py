"""Single-threaded BLAS around GPR work, safe under concurrent callers.

The matrices here are small (n <= ~1000): BLAS threads gain little on them, and on a loaded
2-core machine OpenBLAS's spinning threads made a 1,000-example fit 7x slower (14.6 s vs
2.1 s measured). The limit is process-wide, so overlapping users are reference-counted: the
first sets it, the last restores the previous setting.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from threadpoolctl import ThreadpoolController

_lock = threading.Lock()
_users = 0
_controller: ThreadpoolController | None = None
_restore: Any = None


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    global _users, _controller, _restore
    with _lock:
        if _users == 0:
            if _controller is None:
                _controller = ThreadpoolController()
            _restore = _controller.limit(limits=1, user_api="blas")
        _users += 1
    try:
        yield
    finally:
        with _lock:
            _users -= 1
            if _users == 0 and _restore is not None:
                _restore.restore_original_limits()
                _restore = None
