"""A `cmpdb worker`'s heartbeat, kept through lost database connections, or the worker exits.

procrastinate's own heartbeat task ends at its first failed write (a backend terminated
under it, say): the worker then stops taking jobs but waits, without a heartbeat, for the
job it runs, and STALLED_S later every worker's stalled-job loop, its own included, takes
that job over while it still runs. Here a failed write is retried on a fresh pooled
connection; a worker that has written none for ``lost_s`` (shorter than STALLED_S: before
anyone may take its jobs over; a paused process counts too), or whose row is gone (pruned as
stalled: its jobs are no longer its own), exits with EXIT_HEARTBEAT_LOST so that its
supervisor starts a new one.
"""

from __future__ import annotations

import asyncio
import logging
import os
import time
from collections.abc import Awaitable, Callable
from typing import NoReturn

log = logging.getLogger(__name__)

#: sysexits' EX_TEMPFAIL: a temporary failure, worth a restart.
EXIT_HEARTBEAT_LOST = 75


class HeartbeatLostError(Exception):
    """This worker can no longer prove that it is alive: it must not keep its jobs."""


async def keep_beating(
    beat: Callable[[], Awaitable[bool]],
    *,
    interval_s: float,
    retry_s: float,
    lost_s: float,
    clock: Callable[[], float] = time.monotonic,
) -> NoReturn:
    """Call ``beat`` every ``interval_s`` [s], forever; after a failed one, every ``retry_s``.

    ``beat`` writes the heartbeat and answers whether this worker's row still exists. Raises
    HeartbeatLostError once the row is gone, or once ``lost_s`` have passed since the last
    beat that succeeded, even if the next one does: a process paused that long (SIGSTOP, a
    frozen VM) may already have had its jobs taken over.
    """
    last_ok = clock()
    wait_s = interval_s
    while True:
        await asyncio.sleep(wait_s)
        left_s = lost_s - (clock() - last_ok)
        try:  # a hung connection counts as a failed one: it must not stop the count
            # why not asyncio.wait_for: on 3.11 it returns the beat's result and drops a cancel
            # that arrives as the beat ends, and the heartbeat beats on (a caller that cancels
            # once waits forever; procrastinate's shutdown cancels again each second)
            async with asyncio.timeout(max(min(interval_s, left_s), 0.1)):
                present = await beat()
            error = None
        except Exception as exc:
            present, error = True, exc
        silent_s = clock() - last_ok
        if not present:
            raise HeartbeatLostError("this worker's row is gone (pruned as stalled by another)")
        if silent_s >= lost_s:
            cause = f"last error: {error!r}" if error else "was the process paused?"
            raise HeartbeatLostError(f"no heartbeat written for {silent_s:.1f} s ({cause})")
        if error is not None:
            log.warning("heartbeat not written (%r); retrying on a new connection", error)
            wait_s = retry_s
            continue
        if wait_s != interval_s:
            log.info("heartbeat written again after %.1f s", silent_s)
        last_ok, wait_s = clock(), interval_s


def exit_without_heartbeat(reason: HeartbeatLostError) -> NoReturn:
    """End the process now, job threads and all: waiting for a running job would keep it
    without a heartbeat, and another worker takes it over as if this one had been killed."""
    log.critical("cmpdb worker exits (status %d): %s", EXIT_HEARTBEAT_LOST, reason)
    for handler in logging.getLogger().handlers:
        handler.flush()
    os._exit(EXIT_HEARTBEAT_LOST)
