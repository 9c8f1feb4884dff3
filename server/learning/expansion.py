"""Autonomous database expansion (paper §III): generalize, execute, add or learn, repeat.

For each query in order: GPR over the current database predicts a TP (eq. 16); one
execution tells whether it already meets e_c (then it is added with zero learning
iterations), otherwise learning starts from it. With an empty database the first query
starts from a zero TP (case I of Fig. 4). Pure: the database is a list the caller owns,
``on_added`` reports each new CMP, and the loop returns a trace.

Batched expansion (opt-in, ``batch_size`` B > 1) is a deviation from the paper: queries go
in rounds of up to B; every query of a round is generalized from the same database (the
CMPs stored before the round), all are learned side by side in one ``learn`` call (one
batch of the engine), and the converged ones are added in query order before the next
round. Queries of one round therefore do not see each other's CMPs; B = 1 is the paper's
sequential method, exactly. One round runs on one engine, so ``rounds`` closes a round early
where the engine would change (a payload is an engine parameter).
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from numpy.typing import ArrayLike

from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import QUERY_SPACE_KEY, QuerySpace
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray
from server.learning.warm_start import warm_start_p0

PROVENANCE_ZERO = "zero"
PROVENANCE_GENERALIZED = "generalized"
PROVENANCE_LEARNED_FROM_GENERALIZED = "learned_from_generalized"

T = TypeVar("T")


@dataclass(frozen=True)
class Start:
    """A query's first TP and DMP: the GPR estimate over ``n_examples`` CMPs (eq. 16), or
    None for both (and ``std`` inf) when the database is empty. ``variance_ratio``: the
    estimate's ``Generalization.variance_ratio`` (1 without one), which scales the P_0 its
    learning starts from (``warm_start.warm_start_p0``)."""

    query: FloatArray
    tp: TorquePrimitive | None = field(repr=False)
    dmp: Dmp | None = field(repr=False)
    std: float
    n_examples: int
    variance_ratio: float = 1.0


@dataclass(frozen=True)
class ExpansionStep:
    """One query: where its first TP came from, the learning trace, and what was added."""

    query: FloatArray
    n_examples: int
    initial_std: float
    result: LearningResult = field(repr=False)
    cmp: Cmp | None = field(repr=False)
    #: The start's ``variance_ratio`` (1: learned from a cold start's P_0).
    initial_variance_ratio: float = 1.0

    @property
    def provenance(self) -> str:
        if self.n_examples == 0:
            return PROVENANCE_ZERO
        if self.result.iterations == 0:
            return PROVENANCE_GENERALIZED
        return PROVENANCE_LEARNED_FROM_GENERALIZED


def rounds(
    items: Iterable[T], batch_size: int, key: Callable[[T], Hashable] | None = None
) -> Iterator[list[T]]:
    """Consecutive ``items`` in rounds of at most ``batch_size``, in order; a change of
    ``key(item)`` (e.g. the payload, an engine parameter) closes a round early. Lazy."""
    if batch_size < 1:
        raise InvalidInputError("batch_size", f"must be >= 1, got {batch_size}")
    current: list[T] = []
    for item in items:
        if current and (
            len(current) == batch_size or (key is not None and key(item) != key(current[0]))
        ):
            yield current
            current = []
        current.append(item)
    if current:
        yield current


def generalized_starts(
    database: Sequence[Cmp], space: QuerySpace, queries: Sequence[ArrayLike], *, seed: int = 0
) -> list[Start]:
    """Each query's start from one GPR fit over ``database`` (eq. 15-16)."""
    cs = [space.validate_query(q, f"queries[{i}]") for i, q in enumerate(queries)]
    if not database:
        return [Start(c, None, None, float("inf"), 0) for c in cs]
    model = GprModel.fit(list(database), space, seed=seed)
    starts = []
    for c in cs:
        estimate = model.predict(c)
        tp, dmp = estimate.cmp.tp, estimate.cmp.dmp
        n = len(database)
        starts.append(Start(c, tp, dmp, estimate.std_scalar, n, estimate.variance_ratio))
    return starts


def generalized_start(
    database: Sequence[Cmp], space: QuerySpace, query: ArrayLike, *, seed: int = 0
) -> tuple[TorquePrimitive | None, Dmp | None, float]:
    """(TP, DMP, scalar predictive std) predicted at ``query``, or (None, None, inf) if empty."""
    (start,) = generalized_starts(database, space, [query], seed=seed)
    return start.tp, start.dmp, start.std


def learn_round(
    engine: PerStepEngine,
    space: QuerySpace,
    starts: Sequence[Start],
    plans: Sequence[ExecutionPlan],
    *,
    config: LearningConfig,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
) -> list[ExpansionStep]:
    """Execute or learn one round's queries side by side, from their ``starts``.

    ``plans[k]`` is the movement of ``starts[k]``. A generalized estimate is first executed
    as it is (``check_first``): it is stored at once if it meets e_c, else learned from
    the P_0 its variance ratio gives (``warm_start_p0``). The steps hold the converged
    CMPs; adding them is the caller's. ``iter_callback(k, iteration, log)``.
    """
    if len(plans) != len(starts):
        raise InvalidInputError("plans", "needs one plan per start")
    generalized = {start.tp is not None for start in starts}
    if len(generalized) > 1:  # one check_first per learn call
        raise InvalidInputError("starts", "a round's starts share one database")
    M = engine.plant.n_joints
    tps = [
        plan.zero_tp(M) if start.tp is None else plan.retime(start.tp)
        for start, plan in zip(starts, plans, strict=True)
    ]
    check_first = generalized == {True}
    p0s = [
        warm_start_p0(start.variance_ratio, config, plan)
        for start, plan in zip(starts, plans, strict=True)
    ]
    results = learn(
        engine,
        plans,
        tps,
        config,
        check_first=check_first,
        initial_p0=p0s,
        iter_callback=iter_callback,
    )
    steps = []
    for start, plan, result in zip(starts, plans, results, strict=True):
        ratio = start.variance_ratio
        step = ExpansionStep(start.query, start.n_examples, start.std, result, None, ratio)
        if result.converged:
            metadata = {
                QUERY_SPACE_KEY: space.to_dict(),
                "provenance": step.provenance,
                "e_p": result.final.e_p,
                "mean_error_m": result.final.mean_error_m,
                "iterations": result.iterations,
            }
            cmp = Cmp(dmp=plan.dmp, tp=result.tp, c=start.query, metadata=metadata)
            step = ExpansionStep(start.query, start.n_examples, start.std, result, cmp, ratio)
        steps.append(step)
    return steps


def expand(
    engine: PerStepEngine,
    space: QuerySpace,
    queries: Sequence[ArrayLike],
    plan_for: Callable[[FloatArray, Dmp | None], ExecutionPlan],
    *,
    database: Sequence[Cmp] = (),
    config: LearningConfig | None = None,
    batch_size: int = 1,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
    on_added: Callable[[int, Cmp, ExpansionStep], None] | None = None,
) -> list[ExpansionStep]:
    """Expand ``database`` (not modified) by one CMP per query, in order.

    ``plan_for(c, dmp_from_gpr)`` gives the movement to execute for query ``c``: the task's
    own DMP (a demonstration for that goal) or, when it has none, the GPR's DMP.
    ``batch_size``: queries per round (module docstring); 1, the default, is the paper's.
    ``iter_callback(query_index, iteration, log)``; ``on_added(query_index, cmp, step)``.
    """
    config = config or LearningConfig()
    cs = [space.validate_query(q, f"queries[{i}]") for i, q in enumerate(queries)]
    examples = list(database)
    steps: list[ExpansionStep] = []
    for members in rounds(range(len(cs)), batch_size):
        starts = generalized_starts(examples, space, [cs[i] for i in members])
        plans = [plan_for(start.query, start.dmp) for start in starts]

        def forward(
            k: int, iteration: int, log: IterationLog, members: list[int] = members
        ) -> None:
            if iter_callback is not None:
                iter_callback(members[k], iteration, log)

        round_steps = learn_round(
            engine, space, starts, plans, config=config, iter_callback=forward
        )
        for index, step in zip(members, round_steps, strict=True):
            if step.cmp is not None:
                examples.append(step.cmp)
                if on_added is not None:
                    on_added(index, step.cmp, step)
        steps.extend(round_steps)
    return steps
