"""Active database expansion: add the next CMP where the GPR is least sure (beyond the paper).

``next_query`` picks, among candidates in a box of query space, the one with the largest
predictive std (``Generalization.std_scalar``). Special cases, since a GP needs data:

* empty database -> the box centre;
* one example -> the candidate farthest from it (box-normalised distance), because with one
  example every other query has the same prior std;
* candidates tied at the largest std (within ``TIE_STD``) -> the one farthest from all
  examples.

``expand`` runs a whole ordering against a ``produce(query) -> learned Cmp`` callback (the
caller simulates and learns; tests pass an analytic function) and returns a trace of the
largest std over a held-out grid as the database grows, so an active and a uniform-grid
order can be compared (``compare_orders``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import QuerySpace, query_matrix
from server.learning.validation import FloatArray, finite_array

#: std_scalar values this close to the largest count as a tie (normalised units).
TIE_STD = 1e-3

Produce = Callable[[FloatArray], Cmp]
Chooser = Callable[[GprModel | None, int], FloatArray]


@dataclass(frozen=True)
class QueryBox:
    """An axis-aligned box of query space: ``lo`` < ``hi`` per dimension. Shape (K,)."""

    lo: FloatArray
    hi: FloatArray

    def __post_init__(self) -> None:
        lo = finite_array("box.lo", self.lo, (None,))
        hi = finite_array("box.hi", self.hi, (lo.size,))
        if lo.size == 0 or np.any(hi <= lo):
            raise InvalidInputError("box.hi", f"must exceed box.lo in every dimension ({lo}, {hi})")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def n_dims(self) -> int:
        return int(self.lo.size)

    @property
    def centre(self) -> FloatArray:
        return 0.5 * (self.lo + self.hi)

    def unit(self, queries: FloatArray) -> FloatArray:
        """Queries mapped to the unit box, so distances weigh every dimension alike."""
        return (queries - self.lo) / (self.hi - self.lo)

    def grid(self, n_per_dim: int, *, cell_centres: bool = False) -> FloatArray:
        """A regular grid, edges included (or cell centres). Shape (n_per_dim**K, K)."""
        if int(n_per_dim) != n_per_dim or n_per_dim < 1:
            raise InvalidInputError("n_per_dim", f"must be an integer >= 1, got {n_per_dim!r}")
        n = int(n_per_dim)
        centred = cell_centres or n == 1
        u = (np.arange(n) + 0.5) / n if centred else np.linspace(0.0, 1.0, n)
        axes = [lo + u * (hi - lo) for lo, hi in zip(self.lo, self.hi, strict=True)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, self.n_dims)

    def random(self, n: int, *, seed: int) -> FloatArray:
        """``n`` seeded uniform samples. Shape (n, K)."""
        rng = np.random.default_rng(seed)
        return self.lo + rng.uniform(size=(int(n), self.n_dims)) * (self.hi - self.lo)


@dataclass(frozen=True)
class ActiveChoice:
    """The chosen query Shape (K,), its std_scalar (None without a GP) and why it was chosen."""

    query: FloatArray
    std_scalar: float | None
    reason: str


def next_query(
    box: QueryBox,
    model: GprModel | None,
    *,
    candidates: ArrayLike | None = None,
    n_random: int = 512,
    seed: int = 0,
) -> ActiveChoice:
    """The candidate with the highest predictive std (see the module docstring for n < 2).

    ``candidates`` default: ``n_random`` seeded uniform samples of the box. Shape (m, K).
    """
    if model is None or model.n_examples == 0:
        return ActiveChoice(box.centre, None, "empty database: box centre")
    if model.space.n_dims != box.n_dims:
        raise InvalidInputError("box", f"has {box.n_dims} dims, model {model.space.n_dims}")
    if candidates is None:
        Q = box.random(n_random, seed=seed)
    else:
        Q = query_matrix(candidates, model.space, "candidates")
        if Q.shape[0] == 0:
            raise InvalidInputError("candidates", "empty")
        if np.any(box.lo > Q) or np.any(box.hi < Q):
            raise InvalidInputError("candidates", "must lie inside the box")
    if model.n_examples == 1:
        best = int(np.argmax(_distance_to_nearest(box.unit(Q), box.unit(model.queries))))
        return ActiveChoice(Q[best], None, "one example: farthest candidate")
    std = model.std_scalar_at(Q)
    # Ties (several candidates at the prior std, common while the database is sparse) go to
    # the one farthest from every example, so a flat std still spreads the queries out.
    tied = std >= std.max() - TIE_STD
    gaps = _distance_to_nearest(box.unit(Q[tied]), box.unit(model.queries))
    best = int(np.flatnonzero(tied)[np.argmax(gaps)])
    return ActiveChoice(Q[best], float(std[best]), "highest predictive std")


def _distance_to_nearest(points: FloatArray, examples: FloatArray) -> FloatArray:
    """Distance of each point to its nearest example. Shapes (m, K), (n, K) -> (m,)."""
    return np.sqrt(((points[:, None, :] - examples[None, :, :]) ** 2).sum(axis=-1).min(axis=1))


@dataclass(frozen=True)
class ExpansionStep:
    """State after adding one CMP: database size, the query added, held-out figures.

    ``max_std`` is the largest std_scalar over the held-out grid (``PRIOR_STD`` with one
    example); ``rms_tp_error_nm`` the RMS TP weight error there [N m] when truth is given.
    """

    n_examples: int
    query: FloatArray
    max_std: float
    rms_tp_error_nm: float | None


@dataclass(frozen=True)
class ExpansionTrace:
    order: str
    steps: tuple[ExpansionStep, ...]

    @property
    def max_std(self) -> FloatArray:
        """Shape (n_steps,)."""
        return np.array([step.max_std for step in self.steps])


def expand(
    produce: Produce,
    space: QuerySpace,
    choose: Chooser,
    *,
    budget: int,
    held_out: ArrayLike,
    truth: Sequence[Cmp] | None = None,
    order: str = "custom",
    n_restarts: int = 1,
    seed: int = 0,
    on_step: Callable[[ExpansionStep], None] | None = None,
) -> ExpansionTrace:
    """Grow a database by ``budget`` CMPs: ``choose(model, step) -> query``, ``produce(query)``,
    refit, evaluate on ``held_out`` Shape (m, K). ``truth``: learned CMPs at ``held_out``."""
    if int(budget) != budget or budget < 1:
        raise InvalidInputError("budget", f"must be an integer >= 1, got {budget!r}")
    H = query_matrix(held_out, space, "held_out")
    wanted = None
    if truth is not None:
        if len(truth) != H.shape[0]:
            raise InvalidInputError("truth", f"needs {H.shape[0]} CMPs, one per held-out query")
        wanted = np.stack([_tp_weights(cmp, f"truth[{i}]") for i, cmp in enumerate(truth)])
    examples: list[Cmp] = []
    model: GprModel | None = None
    steps: list[ExpansionStep] = []
    for step in range(int(budget)):
        query = space.validate_query(choose(model, step), f"choose(step {step})")
        examples.append(produce(query))
        model = GprModel.fit(examples, space, n_restarts=n_restarts, seed=seed)
        error = None
        if wanted is not None:
            predicted = np.stack([_tp_weights(model.predict(q).cmp, "prediction") for q in H])
            error = float(np.sqrt(np.mean((predicted - wanted) ** 2)))
        record = ExpansionStep(len(examples), query, float(model.std_scalar_at(H).max()), error)
        steps.append(record)
        if on_step is not None:
            on_step(record)
    return ExpansionTrace(order, tuple(steps))


@dataclass(frozen=True)
class OrderComparison:
    active: ExpansionTrace
    uniform: ExpansionTrace


def uniform_grid_order(box: QueryBox, budget: int, *, seed: int) -> FloatArray:
    """Points of the smallest regular grid with >= ``budget`` points, edges included, in
    seeded random order (a raster order would be a straw man). Shape (budget, K)."""
    n_per_dim = max(2, math.ceil(budget ** (1.0 / box.n_dims) - 1e-9))
    grid = box.grid(n_per_dim)
    return grid[np.random.default_rng(seed).permutation(grid.shape[0])[:budget]]


def compare_orders(
    produce: Produce,
    box: QueryBox,
    space: QuerySpace,
    *,
    budget: int,
    held_out_per_dim: int = 7,
    n_candidates: int = 256,
    with_truth: bool = True,
    seed: int = 0,
) -> OrderComparison:
    """Active vs uniform-grid order on the same held-out grid (cell centres) and budget."""
    held_out = box.grid(held_out_per_dim, cell_centres=True)
    truth = [produce(q) for q in held_out] if with_truth else None
    candidates = box.random(n_candidates, seed=seed)
    uniform = uniform_grid_order(box, budget, seed=seed)

    def choose_active(model: GprModel | None, step: int) -> FloatArray:
        return next_query(box, model, candidates=candidates).query

    def choose_uniform(model: GprModel | None, step: int) -> FloatArray:
        return uniform[step]

    def run(choose: Chooser, order: str) -> ExpansionTrace:
        return expand(
            produce,
            space,
            choose,
            budget=budget,
            held_out=held_out,
            truth=truth,
            order=order,
            seed=seed,
        )

    return OrderComparison(
        active=run(choose_active, "active"), uniform=run(choose_uniform, "uniform")
    )


def _tp_weights(cmp: Cmp, field: str) -> FloatArray:
    if cmp.tp is None:
        raise InvalidInputError(f"{field}.tp", "missing: needs a learned CMP")
    return cmp.tp.w
