"""How a worker process ended, in words for a job's ``failure_reason`` and the log."""

from __future__ import annotations

import signal

#: What usually sends a signal that kills a worker, for whoever reads the reason.
_LIKELY_CAUSE = {
    signal.SIGKILL: "kill -9, or the kernel's out-of-memory killer",
    signal.SIGBUS: "a memory-mapped file it could not write: SQLite's -shm file made "
    "immutable or read-only, or its disk full",
    signal.SIGSEGV: "a crash in native code",
}


def describe_exit(exitcode: int | None) -> str:
    """``multiprocessing``'s exit code (minus the signal that killed it) as words:
    "was killed by SIGKILL (kill -9, or ...)", "exited with status 1"."""
    if exitcode is None:
        return "ended (its exit status is unknown)"
    if exitcode >= 0:
        return f"exited with status {exitcode}"
    try:
        number = signal.Signals(-exitcode)
    except ValueError:
        return f"was killed by signal {-exitcode}"
    cause = _LIKELY_CAUSE.get(number)
    return f"was killed by {number.name}" + (f" ({cause})" if cause else "")
