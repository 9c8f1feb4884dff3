"""Active database expansion: where the next CMP goes, and how fast the std falls."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from server.learning.active import (
    TIE_STD,
    ExpansionStep,
    QueryBox,
    compare_orders,
    expand,
    next_query,
    uniform_grid_order,
)
from server.learning.errors import InvalidInputError
from server.learning.generalize import GOAL_OFFSET_2D, GOAL_OFFSET_3D, GprModel
from tests.utils import synthetic_learned_cmp

BOX = QueryBox(np.array([-0.2, -0.2]), np.array([0.2, 0.2]))
#: Small CMPs (5 bases, 2 joints) keep a refit per step cheap; the map c -> w is the same.
produce = partial(synthetic_learned_cmp, n_dmp_basis=5, n_tp_basis=5, n_joints=2)


def _model(queries) -> GprModel:
    return GprModel.fit([produce(np.asarray(q)) for q in queries], GOAL_OFFSET_2D, n_restarts=1)


def test_empty_database_starts_at_the_box_centre() -> None:
    choice = next_query(BOX, None)
    assert np.array_equal(choice.query, [0.0, 0.0]) and choice.std_scalar is None
    assert "centre" in choice.reason


def test_one_example_goes_to_the_farthest_candidate() -> None:
    candidates = BOX.grid(5)
    choice = next_query(BOX, _model([[0.2, 0.2]]), candidates=candidates)
    assert np.array_equal(choice.query, [-0.2, -0.2])  # the opposite corner
    assert "farthest" in choice.reason


def test_highest_std_candidate_is_chosen() -> None:
    # Examples crowd one half of the box: the other half is the least known.
    rng = np.random.default_rng(4)
    queries = np.column_stack([rng.uniform(-0.2, 0.0, 10), rng.uniform(-0.2, 0.2, 10)])
    model = _model(queries)
    candidates = BOX.grid(9)
    choice = next_query(BOX, model, candidates=candidates)
    std = model.std_scalar_at(candidates)
    assert choice.std_scalar == pytest.approx(std.max(), abs=1e-3)  # within the tie band
    assert choice.query[0] > 0.1  # far from the crowded half
    default = next_query(BOX, model, seed=1)  # seeded random candidates
    assert default.query[0] > 0.0 and np.all(default.query >= BOX.lo)


def test_flat_std_ties_spread_the_queries() -> None:
    # Two close examples with default hyperparameters: both candidates sit at the prior std,
    # so the tie goes to the one farther from the examples, not to the first listed.
    model = _model([[0.1, 0.1], [0.2, 0.2]])
    candidates = np.array([[0.2, -0.2], [-0.2, -0.2]])
    std = model.std_scalar_at(candidates)
    assert abs(std[0] - std[1]) < TIE_STD  # precondition: a tie
    choice = next_query(BOX, model, candidates=candidates)
    assert np.array_equal(choice.query, [-0.2, -0.2])


def test_bad_boxes_and_candidates_are_refused() -> None:
    with pytest.raises(InvalidInputError) as caught:
        QueryBox(np.array([0.0, 0.0]), np.array([0.1, 0.0]))
    assert caught.value.field == "box.hi"
    with pytest.raises(InvalidInputError) as caught:
        QueryBox(np.array([0.0, np.nan]), np.array([0.1, 0.1]))
    assert caught.value.field == "box.lo"
    model = _model([[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]])
    with pytest.raises(InvalidInputError) as caught:
        next_query(BOX, model, candidates=[[0.5, 0.0]])
    assert caught.value.field == "candidates"
    with pytest.raises(InvalidInputError) as caught:
        next_query(BOX, model, candidates=[[0.0, 0.0, 0.0]])
    assert caught.value.field == "candidates"
    box_3d = QueryBox(np.zeros(3), np.ones(3))
    with pytest.raises(InvalidInputError) as caught:
        next_query(box_3d, model)
    assert caught.value.field == "box"
    assert GOAL_OFFSET_3D.n_dims == box_3d.n_dims


def test_grids_and_uniform_order() -> None:
    grid = BOX.grid(3)
    assert grid.shape == (9, 2) and np.array_equal(grid[0], [-0.2, -0.2])
    centres = BOX.grid(2, cell_centres=True)
    np.testing.assert_allclose(sorted(centres[:, 0]), [-0.1, -0.1, 0.1, 0.1], atol=1e-15)
    order = uniform_grid_order(BOX, 7, seed=0)
    assert order.shape == (7, 2)
    assert len({tuple(q) for q in order}) == 7  # distinct points of the 3 x 3 grid
    assert all(any(np.array_equal(q, g) for g in grid) for q in order)


def test_expand_reports_every_step() -> None:
    seen: list[ExpansionStep] = []
    queries = BOX.grid(2)
    trace = expand(
        produce,
        GOAL_OFFSET_2D,
        lambda model, step: queries[step],
        budget=4,
        held_out=BOX.grid(3, cell_centres=True),
        on_step=seen.append,
    )
    assert [step.n_examples for step in trace.steps] == [1, 2, 3, 4]
    assert seen == list(trace.steps)
    # One example gives the prior everywhere off it. So do two corners on one edge (the
    # same dx): off that dx the examples say nothing, and the std there is the prior's. From
    # three corners the largest held-out std shrinks: measured 1.0, 1.0, 0.55, 0.24.
    assert trace.max_std[0] == pytest.approx(1.0) and trace.max_std[1] == pytest.approx(1.0)
    assert np.all(trace.max_std[2:] < 0.75 * trace.max_std[0])
    assert trace.max_std[-1] < 0.4 * trace.max_std[0]
    assert all(step.rms_tp_error_nm is None for step in trace.steps)
    with pytest.raises(InvalidInputError) as caught:
        expand(produce, GOAL_OFFSET_2D, lambda m, s: [0.0, 0.0], budget=0, held_out=queries)
    assert caught.value.field == "budget"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_active_order_shrinks_the_std_at_least_as_fast_as_a_uniform_grid(seed: int) -> None:
    result = compare_orders(produce, BOX, GOAL_OFFSET_2D, budget=12, seed=seed)
    active, uniform = result.active.max_std, result.uniform.max_std
    assert active.shape == uniform.shape == (12,)
    # Largest held-out std averaged over the 12 database sizes, measured for seeds 0..4:
    # active 0.426 0.424 0.426 0.423 0.434, uniform 0.611 0.455 0.528 0.472 0.476.
    assert active.mean() <= uniform.mean()
    # Database size at which the largest std first drops below 0.1: active 8 for every
    # seed 0..4, uniform 10 9 9 9 9.
    n_active = int(np.argmax(active < 0.1)) + 1
    n_uniform = int(np.argmax(uniform < 0.1)) + 1
    assert active.min() < 0.1 and n_active <= n_uniform
    # The true TP error falls with it (RMS over the held-out grid, N m).
    errors = [step.rms_tp_error_nm for step in result.active.steps]
    assert errors[0] is not None and errors[-1] is not None
    assert errors[-1] < 0.01 < errors[0]  # measured 0.80 -> 0.0025 N m (seed 0)
