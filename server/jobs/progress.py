"""Persisting a running job's iterations and checking for cancellation between them."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from sqlalchemy.orm import Session

from db.iteration import IterationMetrics, IterationTrajectory
from db.repository.job_claims import cancel_requested_of_run
from db.repository.jobs import add_iteration, query_iteration_counts
from server.jobs.claim import JobRun
from server.learning.learner import IterationLog
from server.learning.sim.plan import ExecutionPlan

logger = logging.getLogger(__name__)


class JobCancelledError(Exception):
    """Raised between iterations when the job was cancelled or aborted."""


@dataclass
class Progress:
    """The iteration callback of one job: one committed row per execution, and in the same
    transaction the check for a cancel.

    ``iteration`` counts executions over the whole job (resumed jobs go on counting), so
    the rows, the SSE events and the viewer share one order. Every row is written by
    ``run``, so only while the run holds the job.
    """

    run: JobRun
    should_abort: Callable[[], bool] = field(default=lambda: False)
    iteration: int = 0
    #: Executions already persisted per query (a resumed job): its rows' query_iteration
    #: goes on from there, so (query, query_iteration) stays unique.
    done_per_query: dict[int, int] = field(default_factory=dict)

    @classmethod
    def resume(cls, run: JobRun, should_abort: Callable[[], bool]) -> Progress:
        per_query = run.read(lambda session: query_iteration_counts(session, job_id=run.job_id))
        done = sum(per_query.values())
        return cls(run, should_abort, iteration=done, done_per_query=per_query)

    @property
    def job_id(self) -> int:
        return self.run.job_id

    def record(self, query_index: int, plan: ExecutionPlan, log: IterationLog) -> None:
        index = np.searchsorted(plan.times_s, log.times_s)
        tp = log.tp_next if log.tp_next is not None else log.tp
        if not (log.is_finite() and np.all(np.isfinite(tp.w))):
            # A diverged simulation: nothing of it may reach the database. The learner stops
            # this query here and its stop reason becomes the job's failure reason.
            logger.warning("job %s: iteration %s not stored (non-finite)", self.job_id, log.index)
            self.check()
            return
        desired_m = plan.p_d_m[np.clip(index, 0, plan.n_steps - 1)]
        trajectory = IterationTrajectory.from_log(log, desired_m).to_dict()

        def add_and_read_cancel(session: Session) -> bool:
            add_iteration(
                session,
                job_id=self.job_id,
                iteration=self.iteration,
                query_index=query_index,
                query_iteration=self.done_per_query.get(query_index, 0) + log.index,
                metrics=IterationMetrics.from_log(log),
                tp_w=tp.w.tolist(),
                trajectory=trajectory,
            )
            # the check between executions, in the same transaction: one commit per execution
            return cancel_requested_of_run(session, job_id=self.job_id, claim=self.run.claim)

        cancelled = self.run.write(add_and_read_cancel)
        logger.info(
            "job %s: execution %d (query %d, %s): e_p %.4g m, mean error %.3f mm",
            self.job_id,
            self.iteration,
            query_index,
            "learning" if log.learned else "TP fixed",
            log.e_p,
            log.mean_error_m * 1e3,
        )
        self.iteration += 1
        if cancelled or self.should_abort():
            raise JobCancelledError

    def check(self) -> None:
        """JobCancelledError if the job was cancelled; JobSupersededError if taken over."""
        if self.run.cancel_requested() or self.should_abort():
            raise JobCancelledError
