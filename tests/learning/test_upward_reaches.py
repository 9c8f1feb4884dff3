"""Small upward reaches on coman_arm: Coulomb friction stalls them, the gain floor lets them
converge (issue 25).

Without the floor of one execution's eq. 10 gain (eq. 10-11 as written, as before the rule)
the 2 cm and 5 cm reaches are not converged after 15 executions: shoulder joints held by
0.5-0.8 N m of stiction leave a lateral error of ~1 mm, and eq. 11 has averaged over past
executions, so each one moves the TP by 0.05 N m. With the floor (the default) the three reach
e_c within 8 executions (docs/decisions/execution-gain-floor.md). Without friction they take 3.
"""

from __future__ import annotations

import dataclasses

import pytest

from server.experiments.matrix import Movement, run_matrix
from server.learning import rls
from server.learning.robots import load_robot

pytestmark = pytest.mark.slow  # learns 9 movements (a few seconds)

UPWARD_CM = (2, 5, 10)


def _upward() -> list[Movement]:
    return [Movement(f"1 s up {cm} cm", (0.0, 0.0, cm / 100)) for cm in UPWARD_CM]


def test_small_upward_reaches_converge_within_8_executions_on_coman_arm() -> None:
    rows = run_matrix(load_robot("coman_arm"), _upward())
    executions = [r.result.executions for r in rows]  # the checks included
    assert all(r.result.converged for r in rows)
    # Measured 8, 6 and 4. Issue 25's bound of 8 is the tolerance: the 2 cm reach meets it
    # with no margin; the 5 and 10 cm reaches may take one execution more than measured.
    assert executions[0] <= 8
    assert executions[1] <= 7 and executions[2] <= 5


def test_coulomb_friction_is_what_stalls_them_without_the_floor(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    coman = load_robot("coman_arm")

    def frictionless_spec():
        spec = coman.spec_factory()
        for joint in spec.joints:
            joint.frictionloss = 0.0
        return spec

    frictionless = dataclasses.replace(coman, spec_factory=frictionless_spec)
    # eq. 10-11 as written: the floor's factor is 1 everywhere
    monkeypatch.setattr(rls, "execution_gain_scale", lambda G, floor: G * 0.0 + 1.0)
    with_friction = [row.result for row in run_matrix(coman, _upward())]
    without = [row.result for row in run_matrix(frictionless, _upward())]
    # Measured without friction: 3 executions each (e_p 4.06 -> 0.57, 4.16 -> 0.59,
    # 4.23 -> 0.64 mm mean).
    assert all(r.converged and r.executions <= 4 for r in without)
    # With friction: 15 (not converged), 15 (not converged) and 10 executions, 40 against 9.
    assert sum(r.executions for r in with_friction) >= 2 * sum(r.executions for r in without)
