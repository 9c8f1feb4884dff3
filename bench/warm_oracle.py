"""How fast could warm starts be? Exp. 2's 8 reaches with an oracle choice of P_0 per query.

The `expand` protocol (server/experiments/expand.py) learns each reach from the GPR estimate
over those learned before, from P_0 x ``warm_start_p0``'s rule. Here each warm query is
learned from every P_0 of SCALINGS (x ``LearningConfig.p0``, one value for all bases) and
from the rule's, side by side in one batch; the fewest learning iterations count, and that
query's CMP joins the database (a greedy oracle: the best P_0 of each query in hindsight).
The cold/oracle ratio bounds what any one-number P_0 per query can reach; the rule's ratio
is ``cmpdb reproduce expand``'s.

Keys per robot: ``warm_oracle_<robot>_ratio`` (cold iterations over the oracle's),
``_cold``, ``_oracle`` (iteration totals) and ``_best_scaling`` (per query, in learning
order; 0 marks the rule's P_0, -1 a query with no database, learned from zero).
``python -m bench warm_oracle``, or ``python -m bench.warm_oracle coman_arm``.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from server.experiments.expand import WARM_ORDER
from server.experiments.reach import reach_offsets_m
from server.learning.cmp import Cmp
from server.learning.demos import reach_dmp
from server.learning.expansion import generalized_starts
from server.learning.gpr.space import GOAL_OFFSET_2D, QUERY_SPACE_KEY
from server.learning.learner import LearningConfig, learn
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from server.learning.warm_start import warm_start_p0

#: P_0 / p_0 tried per query: the cold start's and three decades down to about P_inf.
SCALINGS = (1.0, 0.3, 0.1, 0.03, 0.01, 0.003)
ROBOTS = ("coman_arm", "iiwa14")


def oracle(robot_name: str, config: LearningConfig | None = None) -> dict[str, object]:
    """Cold and greedy-oracle iteration totals of the 8 reaches on ``robot_name``."""
    config = config or LearningConfig()
    robot = load_robot(robot_name)
    offsets = reach_offsets_m(8)
    plans = plans_for(robot, [reach_dmp(robot, offset) for offset in offsets])
    database: list[Cmp] = []
    best_scalings: list[float] = []
    best_iterations: list[int] = []
    with make_engine(robot, nthread=2) as engine:
        cold = sum(r.iterations for r in learn(engine, plans, config=config))
        for i in WARM_ORDER:
            plan, c = plans[i], offsets[i, :2]
            (start,) = generalized_starts(database, GOAL_OFFSET_2D, [c])
            if start.tp is None:
                (result,) = learn(engine, [plan], config=config)
                choice = -1.0
            else:
                rule = warm_start_p0(start.variance_ratio, config, plan)
                p0s = [*(np.full(plan.n_basis, s * config.p0) for s in SCALINGS), rule]
                tps = [plan.retime(start.tp)] * len(p0s)
                results = learn(
                    engine, [plan] * len(p0s), tps, config, check_first=True, initial_p0=p0s
                )
                # unconverged runs last; among the rest the fewest iterations, then the rule
                order = sorted(
                    range(len(results)),
                    key=lambda k: (not results[k].converged, results[k].iterations, -k),
                )
                k = order[0]
                result = results[k]
                choice = 0.0 if k == len(SCALINGS) else SCALINGS[k]
            if not result.converged:
                raise RuntimeError(f"{robot_name}: query {i} converged from no P_0")
            metadata = {QUERY_SPACE_KEY: GOAL_OFFSET_2D.to_dict()}
            database.append(Cmp(dmp=plan.dmp, tp=result.tp, c=c, metadata=metadata))
            best_scalings.append(choice)
            best_iterations.append(result.iterations)
    warm = sum(best_iterations)
    prefix = f"warm_oracle_{robot_name}"
    return {
        f"{prefix}_ratio": cold / warm if warm else float("inf"),
        f"{prefix}_cold": float(cold),
        f"{prefix}_oracle": float(warm),
        f"{prefix}_best_scaling": best_scalings,
        f"{prefix}_iterations": best_iterations,
    }


def run(robots: tuple[str, ...] = ROBOTS) -> dict[str, object]:
    figures: dict[str, object] = {}
    for name in robots:
        figures |= oracle(name)
    return figures


if __name__ == "__main__":
    print(json.dumps(run(tuple(sys.argv[1:]) or ROBOTS), indent=2))
