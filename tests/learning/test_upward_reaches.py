"""Small upward reaches on coman_arm stall just above e_c: Coulomb friction is the cause.

Issue 25 asks for 1 s upward reaches of 2, 5 and 10 cm to converge within 8 executions.
They do not yet (measured: 2 cm not converged after 15, e_p 4.60 -> 1.08 mm mean; 5 cm and
10 cm converged after 12 and 8, the fixed-TP checks included: 15+ and 10 before the check
rule skipped the checks a failed one predicts to fail, server.learning.check_rule). The
remaining error is lateral, with the
shoulder joints stuck in stiction: eq. 13's signal from a ~1 mm error is far below the
0.5-0.8 N m friction of coman_arm's joints, so each execution moves the TP by little.
The first test measures that the friction, not the method, makes the difference. On the
paper's eq. 10-11 (the default) they still stall or take 8-15, so they are not in the
learning matrix.
The opt-in floor of one execution's eq. 10 gain (``gain_floor``,
docs/decisions/execution-gain-floor.md) lets all three converge within 8: the second test.
"""

from __future__ import annotations

import dataclasses

import pytest

from server.experiments.matrix import Movement, run_matrix
from server.learning.robots import load_robot

pytestmark = pytest.mark.slow  # learns 9 movements (about 5 s)

UPWARD_CM = (2, 5, 10)


def _upward() -> list[Movement]:
    return [Movement(f"1 s up {cm} cm", (0.0, 0.0, cm / 100)) for cm in UPWARD_CM]


def test_coulomb_friction_is_what_stalls_small_upward_reaches_on_coman_arm() -> None:
    coman = load_robot("coman_arm")

    def frictionless_spec():
        spec = coman.spec_factory()
        for joint in spec.joints:
            joint.frictionloss = 0.0
        return spec

    frictionless = dataclasses.replace(coman, spec_factory=frictionless_spec)
    with_friction = [row.result for row in run_matrix(coman, _upward())]
    without = [row.result for row in run_matrix(frictionless, _upward())]
    # Measured without friction: 3 executions each (e_p 4.06 -> 0.57, 4.16 -> 0.59,
    # 4.23 -> 0.64 mm mean).
    assert all(r.converged and r.executions <= 4 for r in without)
    # With friction: 15 (not converged), 12 and 8 executions, 35 against 9.
    # With the opt-in gain floor all three converge within 8 (the test below); on the
    # paper's method they do not, so they stay out of the learning matrix (issue 25).
    assert sum(r.executions for r in with_friction) >= 2 * sum(r.executions for r in without)


def test_with_the_gain_floor_they_converge_within_8_executions() -> None:
    rows = run_matrix(load_robot("coman_arm"), _upward(), gain_floor=True)
    assert all(r.result.converged for r in rows)
    executions = [r.result.executions for r in rows]  # the checks included
    # Measured 7, 6 and 4 executions (e_p mean 4.60 -> 0.97, 5.14 -> 0.60 and 5.39 -> 0.72
    # mm; 8, 6 and 4 before the check rule skipped a check that failed). Issue 25's bound of 8
    # is the tolerance: the 2 cm reach meets it with a margin of one, the 5 and 10 cm reaches
    # may take one execution more than measured.
    assert executions[0] <= 8
    assert executions[1] <= 7 and executions[2] <= 5
