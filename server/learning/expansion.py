"""Autonomous database expansion (paper §III): generalize, execute, add or learn, repeat.

For each query in order: GPR over the current database predicts a TP (eq. 16); one
execution tells whether it already meets e_c (then it is added with zero learning
iterations), otherwise learning starts from it. With an empty database the first query
starts from a zero TP (case I of Fig. 4). Pure: the database is a list the caller owns,
``on_added`` reports each new CMP, and the loop returns a trace.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from numpy.typing import ArrayLike

from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import QUERY_SPACE_KEY, QuerySpace
from server.learning.learner import Engine, IterationLog, LearningConfig, LearningResult, learn
from server.learning.sim.plan import ExecutionPlan
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray

PROVENANCE_ZERO = "zero"
PROVENANCE_GENERALIZED = "generalized"
PROVENANCE_LEARNED_FROM_GENERALIZED = "learned_from_generalized"


@dataclass(frozen=True)
class ExpansionStep:
    """One query: where its first TP came from, the learning trace, and what was added."""

    query: FloatArray
    n_examples: int
    initial_std: float
    result: LearningResult = field(repr=False)
    cmp: Cmp | None = field(repr=False)

    @property
    def provenance(self) -> str:
        if self.n_examples == 0:
            return PROVENANCE_ZERO
        return (
            PROVENANCE_GENERALIZED
            if self.result.iterations == 0
            else (PROVENANCE_LEARNED_FROM_GENERALIZED)
        )


def generalized_start(
    database: Sequence[Cmp], space: QuerySpace, query: ArrayLike, *, seed: int = 0
) -> tuple[TorquePrimitive | None, Dmp | None, float]:
    """(TP, DMP, scalar predictive std) predicted at ``query``, or (None, None, inf) if empty."""
    if not database:
        return None, None, float("inf")
    model = GprModel.fit(list(database), space, seed=seed)
    estimate = model.predict(query)
    return estimate.cmp.tp, estimate.cmp.dmp, estimate.std_scalar


def expand(
    engine: Engine,
    space: QuerySpace,
    queries: Sequence[ArrayLike],
    plan_for: Callable[[FloatArray, Dmp | None], ExecutionPlan],
    *,
    database: Sequence[Cmp] = (),
    config: LearningConfig | None = None,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
    on_added: Callable[[int, Cmp, ExpansionStep], None] | None = None,
) -> list[ExpansionStep]:
    """Expand ``database`` (not modified) by one CMP per query, in order.

    ``plan_for(c, dmp_from_gpr)`` gives the movement to execute for query ``c``: the task's
    own DMP (a demonstration for that goal) or, when it has none, the GPR's DMP.
    ``iter_callback(query_index, iteration, log)``; ``on_added(query_index, cmp, step)``.
    """
    config = config or LearningConfig()
    examples = list(database)
    steps: list[ExpansionStep] = []
    for index, raw_query in enumerate(queries):
        c = space.validate_query(raw_query, f"queries[{index}]")
        tp0, dmp0, std = generalized_start(examples, space, c)
        plan = plan_for(c, dmp0)
        generalized = tp0 is not None
        if tp0 is None:
            tp0 = plan.zero_tp(engine.plant.n_joints)
        else:
            # Weights live on the phase s: a TP predicted for another duration is re-tied to
            # this plan's (a start, not the answer; the learner corrects it).
            tp0 = TorquePrimitive(w=tp0.w, tau_s=plan.tau_s, alpha_s=plan.alpha_s)
            plan.check_tp(tp0)

        def forward(_: int, iteration: int, log: IterationLog, index: int = index) -> None:
            if iter_callback is not None:
                iter_callback(index, iteration, log)

        # A generalized estimate is first executed as it is: stored at once if it meets e_c.
        (result,) = learn(
            engine, [plan], [tp0], config, check_first=generalized, iter_callback=forward
        )
        step = ExpansionStep(c, len(examples), std, result, cmp=None)
        if result.converged:
            metadata = {
                QUERY_SPACE_KEY: space.to_dict(),
                "provenance": step.provenance,
                "e_p": result.final.e_p,
                "mean_error_m": result.final.mean_error_m,
                "iterations": result.iterations,
            }
            cmp = Cmp(dmp=plan.dmp, tp=result.tp, c=c, metadata=metadata)
            step = replace(step, cmp=cmp)
            examples.append(cmp)
            if on_added is not None:
                on_added(index, cmp, step)
        steps.append(step)
    return steps
