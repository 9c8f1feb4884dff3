"""Beyond the paper: active expansion, and queries over duration and payload.

``run_active``: pick each next reach goal where the GPR's predictive std is highest and
compare how the largest std over a held-out grid falls against a uniform-grid order, each
query learned in simulation. ``run_duration_payload``: a database over goal offset,
movement duration and end-effector payload; a new (duration, payload) variant is learned
from zero and from the GPR estimate, and the iterations compared.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.learning.active import OrderComparison, QueryBox, compare_orders
from server.learning.cmp import Cmp
from server.learning.demos import reach_dmp
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import GOAL_DURATION_PAYLOAD, GOAL_OFFSET_2D, QUERY_SPACE_KEY
from server.learning.learner import LearningConfig, LearningResult, learn
from server.learning.robots import Robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray
from server.learning.warm_start import warm_start_p0


def _learn_query(
    robot: Robot,
    c: FloatArray,
    config: LearningConfig,
    tp0: TorquePrimitive | None = None,
    variance_ratio: float = 1.0,
) -> tuple[LearningResult, Cmp]:
    """Learn the reach of query c = (dx, dy[, duration_s, payload_kg]); from ``tp0``, a GPR
    estimate with ``variance_ratio``, when given (``warm_start_p0``)."""
    duration = float(c[2]) if c.size > 2 else 1.0
    payload = float(c[3]) if c.size > 3 else 0.0
    (plan,) = plans_for(robot, [reach_dmp(robot, np.array([c[0], c[1], 0.0]), duration)])
    if tp0 is not None:
        tp0 = plan.retime(tp0)
    with make_engine(robot, payload_kg=payload) as engine:
        (result,) = learn(
            engine,
            [plan],
            None if tp0 is None else [tp0],
            config,
            check_first=tp0 is not None,
            initial_p0=[warm_start_p0(variance_ratio, config, plan)],
        )
    space = GOAL_OFFSET_2D if c.size == 2 else GOAL_DURATION_PAYLOAD
    cmp = Cmp(dmp=plan.dmp, tp=result.tp, c=c, metadata={QUERY_SPACE_KEY: space.to_dict()})
    return result, cmp


def run_active(
    robot: Robot,
    *,
    budget: int = 8,
    half_width_m: float = 0.14,
    seed: int = 0,
    config: LearningConfig | None = None,
) -> OrderComparison:
    """Active vs uniform-grid order over the goal-offset box [-w, w]^2 (learned in sim)."""
    config = config or LearningConfig()
    box = QueryBox(lo=np.array([-half_width_m] * 2), hi=np.array([half_width_m] * 2))

    def produce(query: FloatArray) -> Cmp:
        return _learn_query(robot, np.asarray(query, dtype=float), config)[1]

    return compare_orders(
        produce, box, GOAL_OFFSET_2D, budget=budget, with_truth=False, held_out_per_dim=5, seed=seed
    )


@dataclass(frozen=True)
class VariantResult:
    query: FloatArray
    zero_iterations: int
    generalized_iterations: int
    zero_first_mean_error_m: float
    generalized_first_mean_error_m: float


def run_duration_payload(
    robot: Robot,
    *,
    directions_rad: Sequence[float] = (0.0, np.pi / 2),
    durations_s: Sequence[float] = (0.8, 1.2),
    payloads_kg: Sequence[float] = (0.0, 1.0),
    queries: Sequence[Sequence[float]] | None = None,
    config: LearningConfig | None = None,
) -> tuple[list[VariantResult], int]:
    """Database over (dx, dy, duration, payload) corners; interior variants learned twice.

    Returns the per-variant comparison and the database size.
    """
    config = config or LearningConfig()
    radius = 0.14
    database = []
    for angle, duration, payload in itertools.product(directions_rad, durations_s, payloads_kg):
        c = np.array([radius * np.cos(angle), radius * np.sin(angle), duration, payload])
        database.append(_learn_query(robot, c, config)[1])
    model = GprModel.fit(database, GOAL_DURATION_PAYLOAD)
    if queries is None:
        mid_d, mid_p = float(np.mean(durations_s)), float(np.mean(payloads_kg))
        queries = [[radius * np.cos(a), radius * np.sin(a), mid_d, mid_p] for a in directions_rad]
    results = []
    for raw in queries:
        c = np.asarray(raw, dtype=float)
        zero, _ = _learn_query(robot, c, config)
        estimate = model.predict(c)
        warm, _ = _learn_query(robot, c, config, estimate.cmp.tp, estimate.variance_ratio)
        results.append(
            VariantResult(
                c,
                zero.iterations,
                warm.iterations,
                zero.trace[0].mean_error_m,
                warm.trace[0].mean_error_m,
            )
        )
    return results, len(database)


def beyond_to_dict(
    active: OrderComparison, variants: list[VariantResult], n_db: int
) -> dict[str, Any]:
    return {
        "active": {
            "max_std_active": active.active.max_std.tolist(),
            "max_std_uniform": active.uniform.max_std.tolist(),
            "queries_active": [s.query.tolist() for s in active.active.steps],
        },
        "duration_payload": {
            "database_size": n_db,
            "variants": [
                {
                    "query": v.query.tolist(),
                    "zero_iterations": v.zero_iterations,
                    "generalized_iterations": v.generalized_iterations,
                    "zero_first_mean_error_m": v.zero_first_mean_error_m,
                    "generalized_first_mean_error_m": v.generalized_first_mean_error_m,
                }
                for v in variants
            ],
        },
    }
