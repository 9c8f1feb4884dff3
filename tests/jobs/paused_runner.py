"""A run of a job that pauses its own process (SIGSTOP) at a chosen point, for
tests/jobs/test_paused_runner.py: ``python -m tests.jobs.paused_runner URL JOB_ID POINT``.

POINT ``iteration``: before it persists its second execution; ``store``: once its first
round is learned, before the round's CMP is stored. It stops itself so that the pause falls
between two of its transactions, where a paused VM most likely leaves it: paused inside
one, it would hold a lock that only delays the takeover. After SIGCONT it goes on as any run
does, and prints one JSON line: its outcome, and the rows it changed and the transactions
it committed before the pause and after it (counted on its engine, statement by statement).
"""

from __future__ import annotations

import json
import logging
import os
import signal
import sys
from collections.abc import Callable
from typing import Any

from sqlalchemy import event
from sqlalchemy.orm import Session

from db.engine import Database
from server.jobs import expand_job
from server.jobs.claim import JobRun
from server.jobs.execute import run_job

WORKER = "paused-runner"
_CHANGES = ("INSERT", "UPDATE", "DELETE")


class Writes:
    """What the run wrote, before its pause and after it."""

    def __init__(self) -> None:
        self.paused = False
        self.counts = {when: {"changed": 0, "commits": 0} for when in ("before", "after")}

    def _now(self) -> dict[str, int]:
        return self.counts["after" if self.paused else "before"]

    def statement(self, _conn: Any, cursor: Any, statement: str, *_args: Any) -> None:
        if statement.lstrip().split(None, 1)[0].upper() in _CHANGES and cursor.rowcount > 0:
            self._now()["changed"] += cursor.rowcount

    def commit(self, _conn: Any) -> None:
        self._now()["commits"] += 1

    def pause(self) -> None:
        os.kill(os.getpid(), signal.SIGSTOP)  # returns once SIGCONT comes
        self.paused = True


def _pause_before_second_write(writes: Writes) -> None:
    original = JobRun.write
    calls = [0]

    def write(self: JobRun, work: Callable[[Session], Any]) -> Any:
        calls[0] += 1
        if calls[0] == 2:
            writes.pause()
        return original(self, work)

    JobRun.write = write  # type: ignore[method-assign]


def _pause_before_first_store(writes: Writes) -> None:
    original = expand_job.run_round

    def run_round(*args: Any, **kwargs: Any) -> Any:
        outcomes = original(*args, **kwargs)
        if not writes.paused:
            writes.pause()
        return outcomes

    expand_job.run_round = run_round  # type: ignore[assignment]


def main() -> None:
    url, job_id, point = sys.argv[1], int(sys.argv[2]), sys.argv[3]
    logging.basicConfig(level=logging.INFO, stream=sys.stderr)
    database = Database.connect(url)
    writes = Writes()
    event.listen(database.engine, "after_cursor_execute", writes.statement)
    event.listen(database.engine, "commit", writes.commit)
    {"iteration": _pause_before_second_write, "store": _pause_before_first_store}[point](writes)
    outcome = run_job(database, job_id, worker=WORKER)
    print(json.dumps({"outcome": outcome, "paused": writes.paused, **writes.counts}), flush=True)


if __name__ == "__main__":
    main()
