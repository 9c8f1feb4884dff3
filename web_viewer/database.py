"""The live view's data from the database: jobs and their persisted iterations.

The viewer's one database adapter (it was ``server.jobs.viewer_source``): it reads through
``db.repository.jobs`` only, and a row's trajectory through ``db.iteration``, so the view
holds no SQL and no second reading of the JSON the runner writes.
"""

from __future__ import annotations

import logging

import numpy as np

from db.engine import Database
from db.iteration import IterationTrajectory
from db.models import JobIterationRecord
from db.repository.jobs import iteration_counts, list_iterations, list_jobs
from db.robot_models import DatabaseRobots
from server.learning.errors import CmpError
from server.learning.robots import Robot
from web_viewer.provider import IterationFrame, JobSummary

log = logging.getLogger(__name__)
#: Rows read per poll: the viewer asks again from the last one it got.
FRAMES_PER_READ = 200


def frame_of(job_id: str, row: JobIterationRecord) -> IterationFrame | None:
    """The row as a frame; None when it has nothing to draw. Raises CmpError on a bad row."""
    if row.tp_w is None or not row.trajectory or "times_s" not in row.trajectory:
        return None
    traj = IterationTrajectory.from_dict(row.trajectory)
    return IterationFrame(
        job_id=job_id,
        plan_index=row.query_index,
        iteration=row.iteration,
        e_p=row.e_p,
        mean_error_m=row.mean_error_m,
        times_s=traj.times_s,
        path_m=traj.positions_m,
        qpos=traj.qpos,
        desired_m=traj.desired_m,
        # the TP this execution ran with (row.tp_w is the updated one that the next
        # iteration starts from): the chart pairs it with the path
        tp_w=np.asarray(row.tp_w if traj.tp_executed_w is None else traj.tp_executed_w),
        tp_tau_s=traj.tp_tau_s,
        tp_alpha_s=traj.tp_alpha_s,
        final=traj.converged,
        contact_force_n=traj.contact_force_n,
        contact_points_m=traj.contact_points_m,
    )


class DatabaseViewerProvider:
    """Implements ``web_viewer.provider.ViewerProvider`` on the jobs tables.

    ``iteration`` of a frame is the job-wide execution counter (the rows' order, which
    a resumed job continues), not the per-movement one, so ``frames(after=...)`` and the
    slider share one order with the SSE stream.
    """

    def __init__(self, database: Database, *, max_jobs: int = 50) -> None:
        self.database = database
        self.max_jobs = max_jobs
        self._skipped: set[tuple[str, int]] = set()
        self._robots = DatabaseRobots(database)

    def load_robot(self, name: str) -> Robot:
        """The robot a job names: built in, or registered in the database (its meshes come
        from the stored zip: the view draws the arm's own model)."""
        return self._robots.load_robot(name)

    def jobs(self) -> list[JobSummary]:
        with self.database.read() as session:
            records, _ = list_jobs(session, limit=self.max_jobs)  # newest first
            # one grouped count per poll, not one query per job (the viewer polls at 5 Hz)
            counts = iteration_counts(session, job_ids=[record.id for record in records])
            return [
                JobSummary(
                    id=str(record.id),
                    robot=str(record.params.get("robot", "")),
                    status=record.status,
                    iterations_done=counts[record.id],
                )
                for record in reversed(records)  # the protocol: oldest first
            ]

    def frames(self, job_id: str, after: int = -1) -> list[IterationFrame]:
        with self.database.read() as session:
            rows = list_iterations(session, job_id=int(job_id), after=after, limit=FRAMES_PER_READ)
        frames = []
        for row in rows:
            try:
                frame = frame_of(job_id, row)
            except (CmpError, KeyError, TypeError, ValueError) as exc:
                # one bad row must not stop the view (it would fail on every poll): skip it
                if (job_id, row.iteration) not in self._skipped:
                    self._skipped.add((job_id, row.iteration))
                    log.error("live view: job %s iteration %s: %s", job_id, row.iteration, exc)
                continue
            if frame is not None:
                frames.append(frame)
        return frames
