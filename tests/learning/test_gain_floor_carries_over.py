"""The opt-in gain floor's results carry over to the paper's method (eq. 10-11 as written).

A TP learned with ``gain_floor`` on (docs/decisions/execution-gain-floor.md) is an ordinary
TP: the floor scales eq. 10's step, never eq. 11's P nor eq. 7-8. So (1) its weights, with
the P eq. 11 reached over the same executions, go on learning on the paper's eq. 10-11 for
20 executions without leaving e_c, and (2) its gains record differs from a TP learned
without only in ``learning_gain_floor``, which the GPR rule does not read: the two are
examples of one database.
"""

from __future__ import annotations

import numpy as np
import pytest

from server.experiments.matrix import Movement, run_matrix
from server.jobs.gains import GAIN_FLOOR_KEY, compatible, gains_record
from server.learning.params import learning_params
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine

pytestmark = pytest.mark.slow  # learns 2 movements, then 20 executions of both

MOVEMENTS = (
    Movement("1 s up 5 cm", (0.0, 0.0, 0.05)),  # stalls without the floor
    Movement("reach 1 s 14 cm", (0.14, 0.0, 0.0)),  # an ordinary reach
)
CONTINUED = 20  # executions on eq. 10-11 as written


def test_tps_learned_with_the_floor_keep_learning_on_the_papers_method() -> None:
    coman = load_robot("coman_arm")
    params = learning_params(coman)
    assert not params.gain_floor  # the default is the paper's
    rows = run_matrix(coman, MOVEMENTS, gain_floor=True)
    assert all(row.result.converged for row in rows)  # measured: 6 and 3 executions
    plans = [m.plan(coman) for m in MOVEMENTS]
    regressions = []
    for row, plan in zip(rows, plans, strict=True):
        # eq. 11's P over the learning executions: it never sees the error nor the floor
        path = RecursiveRegression(np.zeros((1, plan.n_basis)), P0=params.p0, lam=params.lam)
        for _ in range(row.result.iterations):
            path.shared_iteration_gains(plan.schedule(params.lam))
        regression = RecursiveRegression(row.result.tp.w.copy(), lam=params.lam)
        regression.P = np.tile(path.P[0], (coman.dof, 1))
        regressions.append(regression)
    e_c = np.array([row.result.e_c for row in rows])
    ratios = []
    with make_engine(coman) as paper:  # gain_floor False: eq. 10-11 as written
        assert not paper.gain_floor
        for _ in range(CONTINUED):
            records = paper.run(plans, regressions, [True, True])
            ratios.append(np.array([r.e_p for r in records]) / e_c)
    ratios_arr = np.array(ratios)  # (CONTINUED, 2): e_p / e_c per execution
    # Measured: up 5 cm 0.56 -> 0.15, the 14 cm reach 0.28 -> 0.07, falling every execution.
    assert np.all(ratios_arr < 1.0)  # within e_c throughout
    assert np.all(ratios_arr[-1] < ratios_arr[0])  # and better at the end: no divergence
    assert np.all(np.isfinite(np.stack([r.w for r in regressions])))


def test_a_tp_learned_with_the_floor_is_a_gpr_example_with_those_learned_without() -> None:
    coman = load_robot("coman_arm")
    gains = coman.gains["low"]
    floored = gains_record(gains, learning_params(coman, gain_floor=True))
    plain = gains_record(gains, learning_params(coman))
    assert floored[GAIN_FLOOR_KEY] == 1.0 and GAIN_FLOOR_KEY not in plain  # marked, only when on
    assert {k for k in floored if floored[k] != plain.get(k)} == {GAIN_FLOOR_KEY}
    # the rule compares the impedance gains (and engine, model): both are admitted
    assert compatible(floored, gains) and compatible(plain, gains)
