"""Single-threaded BLAS around GPR work, safe under concurrent callers.

The matrices here are small (n <= ~1000): BLAS threads gain little on them, and on a loaded
machine OpenBLAS's spinning threads cost far more (docs/decisions/blas-single-thread.md). The
limit is process-wide, so overlapping users are reference-counted: the first sets it, the
last restores the previous setting.

A service pins the limit once for its whole process (:func:`pin_single_threaded_blas`):
setting and restoring it around every prediction cost a fifth of a /generalize request.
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
_pinned = False


def pin_single_threaded_blas() -> None:
    """One BLAS thread for the rest of this process; :func:`single_threaded_blas` then costs
    nothing. For processes that only ever do small GPR work (the API)."""
    global _controller, _pinned
    with _lock:
        if _pinned:
            return
        if _controller is None:
            _controller = ThreadpoolController()
        _controller.limit(limits=1, user_api="blas")  # never restored
        _pinned = True


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    global _users, _controller, _restore
    if _pinned:
        yield
        return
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
