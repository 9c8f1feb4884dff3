"""A worker process ends with the service that started it: no orphans.

A ``kill -9`` of ``cmpdb serve`` alone left its workers running with parent 1, at 190-340 MB
each, writing their jobs to the end (issue 28). Two guards, either of which suffices:

- Linux's parent-death signal (``prctl(PR_SET_PDEATHSIG)``): the kernel sends SIGKILL the
  moment the parent goes, whatever the worker is doing (a long MuJoCo call holds the GIL).
  It fires when the *thread* that forked the worker ends, not its process: the embedded
  runner forks from its supervisor thread, which lives as long as the runner.
- A daemon thread that polls ``os.getppid()`` every ``PARENT_POLL_S``, on any POSIX system.

The job a worker held stays ``running`` on it; the next start of the service marks it
``interrupted`` and ``POST .../resume`` continues it.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
import time

log = logging.getLogger(__name__)
#: prctl option (linux/prctl.h).
PR_SET_PDEATHSIG = 1
#: How often the watch thread looks for its parent [s].
PARENT_POLL_S = 0.25
#: Exit status of a worker that found its service gone (EX_SOFTWARE of sysexits.h).
EXIT_ORPHANED = 70


def follow_parent(parent_pid: int) -> bool:
    """Exit this process when ``parent_pid`` does; True if the kernel's parent-death signal
    is armed (Linux), else only the watch thread guards."""
    armed = _arm_parent_death_signal()
    if os.getppid() != parent_pid:  # it died before the signal was armed
        os._exit(EXIT_ORPHANED)
    watch = threading.Thread(
        target=_watch_parent, args=(parent_pid,), name="cmpdb-parent-watch", daemon=True
    )
    watch.start()
    return armed


def _arm_parent_death_signal() -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0:
            return True
        error = os.strerror(ctypes.get_errno())
    except (OSError, AttributeError) as exc:  # no libc symbol: a libc without prctl
        error = repr(exc)
    log.warning("parent-death signal not armed (%s): the watch thread alone guards", error)
    return False


def _watch_parent(parent_pid: int) -> None:
    while os.getppid() == parent_pid:
        time.sleep(PARENT_POLL_S)
    log.warning("the service (pid %d) is gone: worker %d exits", parent_pid, os.getpid())
    os._exit(EXIT_ORPHANED)
