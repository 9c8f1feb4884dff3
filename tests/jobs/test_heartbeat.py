"""The worker heartbeat's rules (server/jobs/heartbeat.py) with a fake write, in real time
at 50 ms a beat: retried after a failure, lost after ``lost_s`` or without a row; and a
worker's stalled-job loop never takes over a job the worker runs itself."""

from __future__ import annotations

import asyncio
import itertools
import time
from types import SimpleNamespace
from typing import Any

import procrastinate.worker
import pytest

from server.jobs import distributed
from server.jobs.heartbeat import HeartbeatLostError, keep_beating
from server.jobs.team_worker import TeamWorker

INTERVAL_S, RETRY_S, LOST_S = 0.05, 0.01, 0.3
#: Scheduling slack on a loaded 2-core machine [s].
SLACK_S = 0.15


def _beats(outcomes: list[object]) -> tuple[Any, list[float]]:
    """A beat answering each of ``outcomes`` in turn (an exception is raised, "hang" never
    answers), then True; and the times it was called."""
    called: list[float] = []

    async def beat() -> bool:
        called.append(time.monotonic())
        outcome = outcomes.pop(0) if outcomes else True
        if outcome == "hang":
            await asyncio.sleep(3600)
        if isinstance(outcome, Exception):
            raise outcome
        return bool(outcome)

    return beat, called


async def _keep(beat: Any, run_s: float) -> None:
    await asyncio.wait_for(
        keep_beating(beat, interval_s=INTERVAL_S, retry_s=RETRY_S, lost_s=LOST_S), run_s
    )


def test_failed_beats_are_retried_and_the_heartbeat_goes_on() -> None:
    beat, called = _beats([OSError("terminated")] * 3)
    with pytest.raises(TimeoutError):  # still beating when the test stops it
        asyncio.run(_keep(beat, 0.6))
    # called[0:3] failed: each was followed by a 10 ms retry, not a 50 ms wait.
    retries = [b - a for a, b in itertools.pairwise(called[:4])]
    assert all(r < INTERVAL_S for r in retries), retries
    assert len(called) >= 8  # 0.6 s at 50 ms a beat, after 3 failures: ~12


@pytest.mark.parametrize("failure", [OSError("terminated"), "hang"])
def test_no_heartbeat_for_lost_s_ends_it(failure: object) -> None:
    beat, _called = _beats([failure] * 1000)
    started = time.monotonic()
    with pytest.raises(HeartbeatLostError, match="no heartbeat written"):
        asyncio.run(_keep(beat, 5.0))
    elapsed_s = time.monotonic() - started
    assert LOST_S <= elapsed_s < LOST_S + INTERVAL_S + SLACK_S, elapsed_s


def test_a_pause_longer_than_lost_s_ends_it_though_the_next_beat_works() -> None:
    jump_s = [0.0]
    beat, called = _beats([True, True])

    async def paused_beat() -> bool:
        if len(called) == 2:
            jump_s[0] = 2 * LOST_S  # as if SIGSTOPped between two beats
        return await beat()

    def clock() -> float:
        return time.monotonic() + jump_s[0]

    loop = keep_beating(
        paused_beat, interval_s=INTERVAL_S, retry_s=RETRY_S, lost_s=LOST_S, clock=clock
    )
    with pytest.raises(HeartbeatLostError, match="paused"):
        asyncio.run(asyncio.wait_for(loop, 5.0))
    assert len(called) == 3  # two on time, the third one after the pause


def test_team_worker_replaces_procrastinates_heartbeat() -> None:
    # TeamWorker overrides private names of procrastinate's Worker (pinned in constraints.txt):
    # an upgrade that renames them fails here, not silently on a team's workers.
    assert callable(vars(procrastinate.worker.Worker).get("_update_heartbeat"))
    worker = TeamWorker(app=distributed.make_app("postgresql://nowhere/x"), lost_after_s=1.0)
    assert worker.running_job_ids() == set()


def test_a_missing_worker_row_ends_it_at_once() -> None:
    beat, called = _beats([True, False])
    with pytest.raises(HeartbeatLostError, match="row is gone"):
        asyncio.run(_keep(beat, 5.0))
    assert len(called) == 2


def test_a_cancel_that_arrives_as_a_beat_ends_stops_the_heartbeat() -> None:
    """The race that hung ``make test`` on a loaded host: the test's 0.6 s timeout cancelled
    the heartbeat in the loop turn where a beat ended. On 3.11, ``asyncio.wait_for`` around
    the beat then returned the beat's result and dropped the cancel, so the heartbeat beat
    on and the test, which cancels once, waited forever (procrastinate's shutdown cancels
    again, so a worker only stopped late). Here the cancel is queued from inside the first
    beat, so it lands in that turn every time."""

    async def scenario() -> tuple[bool, int]:
        beats = 0

        async def beat() -> bool:
            nonlocal beats
            beats += 1
            if beats == 1:
                asyncio.get_running_loop().call_soon(task.cancel)
            return True

        task = asyncio.ensure_future(
            keep_beating(beat, interval_s=INTERVAL_S, retry_s=RETRY_S, lost_s=60.0)
        )
        done, _ = await asyncio.wait({task}, timeout=10 * INTERVAL_S)
        if not done:  # the cancel was dropped: stop it while it sleeps between beats
            task.cancel()
            await asyncio.wait({task})
        return task in done and task.cancelled(), beats

    stopped, beats = asyncio.run(scenario())
    assert stopped and beats == 1, f"still beating after {beats} beats"


def test_the_stalled_job_loop_skips_the_workers_own_jobs(monkeypatch) -> None:
    mine, theirs = SimpleNamespace(id=1), SimpleNamespace(id=2)
    taken: list[int] = []

    async def stalled(**_: object) -> list[SimpleNamespace]:
        return [mine, theirs]  # as after this worker's row was pruned: worker_id NULL

    async def take_over(_app: object, _url: str, job: SimpleNamespace) -> None:
        taken.append(job.id)

    monkeypatch.setattr(distributed, "TAKEOVER_POLL_S", 0.01)
    monkeypatch.setattr(distributed, "_take_over", take_over)
    app = SimpleNamespace(job_manager=SimpleNamespace(get_stalled_jobs=stalled))
    loop = distributed._take_over_stalled_jobs(app, "postgresql://x", own=lambda: {1})  # type: ignore[arg-type]
    with pytest.raises(TimeoutError):
        asyncio.run(asyncio.wait_for(loop, 0.2))
    assert taken and set(taken) == {2}  # several rounds, never job 1
