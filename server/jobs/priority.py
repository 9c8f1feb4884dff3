"""The CPU priority of whatever runs jobs: embedded worker processes and `cmpdb worker`."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

#: The lowest priority a process can take (POSIX niceness).
_NICEST = 19


def lower_priority(nice: int) -> None:
    """Add ``nice`` (Settings.job_nice, 0-19) to the niceness of this process, so that an API
    on the same cores takes the CPU first and learning uses what is left.

    On Linux niceness belongs to each thread and new threads inherit their creator's: the
    threads that imports already started (OpenBLAS's pool) are lowered one by one as well.
    """
    if nice <= 0 or not hasattr(os, "setpriority"):
        return
    tasks = Path("/proc/self/task")
    threads = [int(tid.name) for tid in tasks.iterdir()] if tasks.is_dir() else [0]
    for tid in threads:
        with contextlib.suppress(ProcessLookupError):  # a thread that ended meanwhile
            current = os.getpriority(os.PRIO_PROCESS, tid)
            os.setpriority(os.PRIO_PROCESS, tid, min(current + nice, _NICEST))
