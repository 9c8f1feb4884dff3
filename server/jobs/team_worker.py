"""procrastinate's worker as `cmpdb worker` runs it: with our heartbeat (heartbeat.py), and
able to say which jobs it runs, so that its own stalled-job loop never takes them over."""

from __future__ import annotations

from typing import Any

from server.extras import needs
from server.jobs.heartbeat import HeartbeatLostError, exit_without_heartbeat, keep_beating

with needs("team", "the procrastinate job runner (team mode)"):
    import procrastinate.worker

#: The heartbeat, and whether this worker's row still exists (one statement, one round trip).
_BEAT = (
    "UPDATE procrastinate_workers SET last_heartbeat = NOW() WHERE id = %(worker_id)s RETURNING id"
)
#: After a failed heartbeat, the next try [s].
RETRY_S = 1.0


class TeamWorker(procrastinate.worker.Worker):
    """A procrastinate Worker whose heartbeat outlives a lost connection, or exits the
    process after ``lost_after_s`` [s] without one."""

    def __init__(self, *args: Any, lost_after_s: float, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.lost_after_s = lost_after_s

    def running_job_ids(self) -> set[int]:
        """procrastinate ids of the jobs this worker has fetched and not yet finished."""
        return {int(c.job.id) for c in self._running_jobs.values() if c.job.id is not None}

    async def _update_heartbeat(self) -> None:
        # Replaces procrastinate's side task of the same name, which ends at its first error.
        try:
            await keep_beating(
                self._beat,
                interval_s=self.update_heartbeat_interval,
                retry_s=RETRY_S,
                lost_s=self.lost_after_s,
            )
        except HeartbeatLostError as lost:
            exit_without_heartbeat(lost)

    async def _beat(self) -> bool:
        rows = await self.app.connector.execute_query_all_async(_BEAT, worker_id=self.worker_id)
        return bool(rows)
