"""Batched expansion (issue 15): rounds of queries generalized from one database snapshot and
learned side by side; batch_size 1 is the paper's sequential expansion, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning.cmp import Cmp
from server.learning.demos import reach_dmp
from server.learning.errors import InvalidInputError
from server.learning.expansion import ExpansionStep, expand, rounds
from server.learning.gpr.space import GOAL_OFFSET_2D
from server.learning.learner import LearningConfig
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for

pytestmark = pytest.mark.slow  # batched expansions, learned: not in make test-fast

#: Six goals on a 10 cm circle; reaches of 0.5 s, and 0.6 s where dy < 0 (plans of two
#: lengths in one round: the engine batches them separately).
QUERIES = [
    [0.1, 0.0],
    [0.0, 0.1],
    [-0.1, 0.0],
    [0.07, 0.07],
    [0.0, -0.1],
    [-0.07, 0.07],
]
CONFIG = LearningConfig(mean_error_m=1e-3)  # e_c: 1 mm mean error per step


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


@pytest.fixture(scope="module")
def plan_for(coman):
    def plan(c, _dmp) -> ExecutionPlan:
        duration_s = 0.6 if c[1] < 0 else 0.5
        return plans_for(coman, [reach_dmp(coman, np.array([c[0], c[1], 0.0]), duration_s)])[0]

    return plan


def _expand(coman, plan_for, queries, **kwargs) -> list[ExpansionStep]:
    with make_engine(coman) as engine:
        return expand(engine, GOAL_OFFSET_2D, queries, plan_for, config=CONFIG, **kwargs)


def test_rounds_close_at_the_batch_size_and_at_a_change_of_key() -> None:
    assert list(rounds(range(7), 3)) == [[0, 1, 2], [3, 4, 5], [6]]
    payloads = [0.0, 0.0, 0.5, 0.5, 0.5, 0.0]
    cut = list(rounds(range(6), 2, key=lambda i: payloads[i]))
    assert cut == [[0, 1], [2, 3], [4], [5]]
    with pytest.raises(InvalidInputError, match="batch_size"):
        next(rounds(range(3), 0))


def test_batched_rounds_give_every_query_a_cmp_within_e_c(coman, plan_for) -> None:
    added: list[int] = []
    steps = _expand(
        coman, plan_for, QUERIES, batch_size=3, on_added=lambda i, cmp, step: added.append(i)
    )
    # Round 1 from an empty database, round 2 from round 1's three CMPs: never its own.
    assert [s.n_examples for s in steps] == [0, 0, 0, 3, 3, 3]
    assert added == list(range(len(QUERIES)))  # every query, added in query order
    for step in steps:
        assert step.cmp is not None and step.result.converged
        assert step.result.final.mean_error_m < CONFIG.mean_error_m  # met e_c, TP fixed
        assert not step.result.final.learned


def test_a_round_learns_each_query_as_if_alone(coman, plan_for) -> None:
    """Side by side changes nothing for a query: bit-equal to learning it alone from the
    same snapshot (the round's)."""
    batched = _expand(coman, plan_for, QUERIES, batch_size=3)
    snapshot = [s.cmp for s in batched[:3] if s.cmp is not None]
    for k in (3, 4, 5):
        (alone,) = _expand(coman, plan_for, [QUERIES[k]], database=snapshot)
        assert alone.result.executions == batched[k].result.executions
        np.testing.assert_array_equal(alone.result.tp.w, batched[k].result.tp.w)


def test_batch_size_one_is_the_sequential_expansion(coman, plan_for) -> None:
    """B = 1: each query generalized from every CMP stored before it (the paper's)."""
    rounds_of_one = _expand(coman, plan_for, QUERIES, batch_size=1)
    database: list[Cmp] = []
    for c, step in zip(QUERIES, rounds_of_one, strict=True):
        (sequential,) = _expand(coman, plan_for, [c], database=database)
        assert step.n_examples == sequential.n_examples == len(database)
        assert step.result.executions == sequential.result.executions
        assert sequential.cmp is not None and step.cmp is not None
        np.testing.assert_array_equal(step.cmp.tp.w, sequential.cmp.tp.w)  # type: ignore[union-attr]
        database.append(sequential.cmp)


def test_retime_ties_the_weights_to_the_plan(coman, plan_for) -> None:
    short, long = plan_for([0.1, 0.0], None), plan_for([0.0, -0.1], None)
    tp = short.zero_tp(coman.dof).with_weights(np.arange(coman.dof * 30.0).reshape(-1, 30))
    retimed = long.retime(tp)
    assert retimed.tau_s == long.tau_s == pytest.approx(0.6)  # [s]
    np.testing.assert_array_equal(retimed.w, tp.w)  # the weights live on the phase s
    wrong = ExecutionPlan(long.dmp, long.dt_s, n_basis=20)
    with pytest.raises(InvalidInputError, match="N=20"):
        wrong.retime(tp)
