"""An expand job's rounds: queries of one engine learned side by side, resumable.

A round is up to ``batch_size`` consecutive queries that share an engine (their payload)
and a learning config (e_c per step); ``server.learning.expansion.rounds`` cuts them. Every
query of a round is generalized from the same snapshot of the database, and all are
learned in one batch of the engine. A query with persisted iterations (an interrupted
round, resumed) goes on from its last persisted TP instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from db.engine import Database
from db.iteration import IterationTrajectory
from db.models import Provenance
from db.repository.jobs import list_iterations
from server.jobs.progress import Progress
from server.learning.cmp import Cmp
from server.learning.expansion import generalized_starts, learn_round
from server.learning.gpr.space import QuerySpace
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray


@dataclass(frozen=True)
class RoundQuery:
    """Query ``index`` of the job: its c, movement, payload [kg] and learning config."""

    index: int
    c: FloatArray
    plan: ExecutionPlan
    payload_kg: float
    config: LearningConfig

    @property
    def engine_key(self) -> tuple[float, LearningConfig]:
        """Queries of one round share this: an engine per payload, one config per call."""
        return self.payload_kg, self.config


@dataclass(frozen=True)
class QueryOutcome:
    """How one query of a round ended; ``tp`` is None unless it converged."""

    query: RoundQuery
    result: LearningResult
    n_examples: int
    provenance: Provenance
    #: What a run interrupted before had done for it (a resumed query), counted in.
    before: Persisted | None = None

    @property
    def tp(self) -> TorquePrimitive | None:
        return self.result.tp if self.result.converged else None

    def summary(self) -> dict[str, Any]:
        """The ``query_results`` fields every outcome has."""
        executions, learning = (
            (0, 0) if self.before is None else (self.before.executions, self.before.learning)
        )
        return {
            "index": self.query.index,
            "iterations": self.result.iterations + learning,
            "executions": self.result.executions + executions,
            "initial_mean_error_m": self.result.trace[0].mean_error_m,
            "final_mean_error_m": self.result.final.mean_error_m,
        }


class EngineByPayload:
    """One open engine at a time, reopened when the payload changes. A context manager."""

    def __init__(self, open_engine: Callable[[float], PerStepEngine]) -> None:
        self._open = open_engine
        self._payload_kg: float | None = None
        self._engine: PerStepEngine | None = None

    def __call__(self, payload_kg: float) -> PerStepEngine:
        if self._engine is None or payload_kg != self._payload_kg:
            self.close()
            self._engine, self._payload_kg = self._open(payload_kg), payload_kg
        return self._engine

    def close(self) -> None:
        if self._engine is not None:
            self._engine.close()
        self._engine = self._payload_kg = None

    def __enter__(self) -> EngineByPayload:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class Persisted:
    """What an interrupted run left of one query: the TP its last persisted execution left,
    and how many executions (learning ones among them) it had made."""

    tp: TorquePrimitive
    executions: int
    learning: int


def persisted_queries(db: Database, job_id: int, *, first_query: int = 0) -> dict[int, Persisted]:
    """Per query index >= ``first_query`` with persisted executions: where it was (resume)."""
    with db.read() as session:
        rows = [r for r in list_iterations(session, job_id=job_id) if r.query_index >= first_query]
    counts: dict[int, list[int]] = {}  # per query: [executions, learning ones]
    tps: dict[int, TorquePrimitive] = {}
    for row in rows:  # in execution order: the last TP of a query wins
        if row.trajectory is None:
            continue
        traj = IterationTrajectory.from_dict(row.trajectory)
        count = counts.setdefault(row.query_index, [0, 0])
        count[0] += 1
        count[1] += int(traj.learned)
        if row.tp_w is not None:
            tps[row.query_index] = TorquePrimitive(
                w=np.array(row.tp_w), tau_s=traj.tp_tau_s, alpha_s=traj.tp_alpha_s
            )
    return {i: Persisted(tp, *counts[i]) for i, tp in tps.items()}


def run_round(
    engine: PerStepEngine,
    space: QuerySpace,
    members: list[RoundQuery],
    snapshot: list[Cmp],
    resumed: dict[int, Persisted],
    progress: Progress,
) -> list[QueryOutcome]:
    """Learn ``members`` (one round) from ``snapshot``; outcomes in query order.

    ``resumed`` queries continue from their persisted TP (in one call of their own, which
    starts with a check of that TP, as the others start with a check of the estimate).
    Every execution is persisted by ``progress``, which also raises on cancellation.
    """
    config = members[0].config
    outcomes: dict[int, QueryOutcome] = {}

    def recorder(batch: list[RoundQuery]) -> Callable[[int, int, IterationLog], None]:
        def on_iteration(k: int, _iteration: int, entry: IterationLog) -> None:
            progress.record(batch[k].index, batch[k].plan, entry)

        return on_iteration

    again = [q for q in members if q.index in resumed]
    if again:
        tps = [q.plan.retime(resumed[q.index].tp) for q in again]
        # checked first, as a resumed learn job (server.jobs.execute): P died with the worker
        results = learn(
            engine,
            [q.plan for q in again],
            tps,
            config,
            check_first=True,
            iter_callback=recorder(again),
        )
        provenance = Provenance.LEARNED_FROM_GENERALIZED if snapshot else Provenance.ZERO
        for q, result in zip(again, results, strict=True):
            outcomes[q.index] = QueryOutcome(
                q, result, len(snapshot), provenance, before=resumed[q.index]
            )
    fresh = [q for q in members if q.index not in resumed]
    if fresh:
        starts = generalized_starts(snapshot, space, [q.c for q in fresh])
        steps = learn_round(
            engine,
            space,
            starts,
            [q.plan for q in fresh],
            config=config,
            iter_callback=recorder(fresh),
        )
        for q, step in zip(fresh, steps, strict=True):
            provenance = Provenance(step.provenance)
            outcomes[q.index] = QueryOutcome(q, step.result, step.n_examples, provenance)
    return [outcomes[q.index] for q in members]
