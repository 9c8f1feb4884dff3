"""The live view's data from the database: jobs and their persisted iterations."""

from __future__ import annotations

import numpy as np

from db.engine import Database
from db.repository.jobs import count_iterations, list_iterations, list_jobs
from web_viewer.provider import IterationFrame, JobSummary


class DatabaseViewerProvider:
    """Implements ``web_viewer.provider.ViewerProvider`` on the jobs tables."""

    def __init__(self, database: Database, *, max_jobs: int = 50) -> None:
        self.database = database
        self.max_jobs = max_jobs

    def jobs(self) -> list[JobSummary]:
        with self.database.read() as session:
            records, _ = list_jobs(session, limit=self.max_jobs)
            return [
                JobSummary(
                    id=str(record.id),
                    robot=str(record.params.get("robot", "")),
                    status=record.status,
                    iterations_done=count_iterations(session, job_id=record.id),
                )
                for record in records
            ]

    def frames(self, job_id: str, after: int = -1) -> list[IterationFrame]:
        with self.database.read() as session:
            rows = list_iterations(session, job_id=int(job_id), after=after, limit=200)
        frames = []
        for row in rows:
            traj = row.trajectory or {}
            if row.tp_w is None or "times_s" not in traj:
                continue
            frames.append(
                IterationFrame(
                    job_id=job_id,
                    plan_index=row.query_index,
                    iteration=row.iteration,
                    e_p=row.e_p,
                    mean_error_m=row.mean_error_m,
                    times_s=np.asarray(traj["times_s"]),
                    path_m=np.asarray(traj["positions_m"]),
                    qpos=np.asarray(traj["qpos"]),
                    desired_m=np.asarray(traj["desired_m"]),
                    tp_w=np.asarray(row.tp_w),
                    tp_tau_s=float(traj["tp_tau_s"]),
                    tp_alpha_s=float(traj["tp_alpha_s"]),
                    final=bool(traj.get("met", False)),
                )
            )
        return frames
