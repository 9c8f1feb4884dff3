"""When a learning execution's TP is checked with the weights fixed (server.learning.check_rule),
on synthetic traces and on the learning matrix's slowest row."""

from __future__ import annotations

import pytest

from server.experiments.matrix import movements, run_matrix
from server.learning.check_rule import check_ratio, should_check
from server.learning.hardware import judge
from server.learning.learner import LearningConfig
from server.learning.robots import load_robot

E_C = 1.0  # e_p in units of e_c: the rule only compares ratios


def test_before_any_check_it_is_check_below() -> None:
    """rho = 1 / 1.5: a learning e_p of 1.49 e_c is checked, 1.51 e_c is not."""
    assert check_ratio([5.0, 1.49], [True, True], 1.5) == pytest.approx(1 / 1.5)
    assert should_check([5.0, 1.49], [True, True], E_C, 1.5)
    assert not should_check([5.0, 1.51], [True, True], E_C, 1.5)
    assert not should_check([5.0, 1.2, 0.9], [True, True, False], E_C, 1.5)  # a check ran last


def test_a_failed_check_sets_rho_for_the_movement() -> None:
    """coman_arm's 3-D 1 s up 10 cm reach (the matrix): the check after a learning e_p of
    1.34 e_c read 1.27 e_c (ratio 0.948). Learning e_p 1.22 and 1.09 e_c then predict 1.16 and
    1.03 e_c: not checked (those checks read 1.15 and 1.02 under the 1.5 e_c rule); 0.94 e_c
    predicts 0.89 and is checked (it read 0.89)."""
    e_p, learned = [5.39, 1.67, 1.34, 1.27], [True, True, True, False]
    assert check_ratio(e_p, learned, 1.5) == pytest.approx(1.27 / 1.34)
    for e_p_next, checked in ((1.22, False), (1.09, False), (0.94, True)):
        e_p, learned = [*e_p, e_p_next], [*learned, True]
        assert should_check(e_p, learned, E_C, 1.5) is checked, e_p_next


def test_rho_stays_between_the_paper_rule_and_check_below() -> None:
    """A fixed TP that tracked worse than its learning run (ratio 1.1) still leaves a learning
    e_p below e_c checked (the paper's stop); one that tracked at half (0.5) never makes a check
    from above check_below x e_c, so check_below = 1.0 checks exactly below e_c."""
    worse = [2.0, 0.95, 1.045]  # learned, learned, check at 1.1x
    assert check_ratio(worse, [True, True, False], 1.5) == 1.0
    assert should_check([*worse, 0.99], [True, True, False, True], E_C, 1.5)
    better = [2.0, 1.4, 0.7]  # check at 0.5x: rho = 1 / 1.5, not 0.5
    assert check_ratio(better, [True, True, False], 1.5) == pytest.approx(1 / 1.5)
    for history, flags in (([5.0], [True]), ([*better, 1.0], [True, True, False, True])):
        assert check_ratio(history, flags, 1.0) == 1.0
        assert not should_check([*history[:-1], 1.01], flags, E_C, 1.0)
        assert should_check([*history[:-1], 0.99], flags, E_C, 1.0)


def test_a_check_first_gives_no_ratio() -> None:
    """A generalized estimate's first execution (check_first) was triggered by no learning
    execution: rho stays 1 / check_below (its 1.3 e_c against no learning e_p)."""
    e_p, learned = [1.3, 1.4], [False, True]
    assert check_ratio(e_p, learned, 1.5) == pytest.approx(1 / 1.5)
    assert should_check(e_p, learned, E_C, 1.5)


def test_hardware_jobs_judge_by_the_same_rule() -> None:
    """judge() (a robot's reported executions): after the failed check at 1.27 e_c, a learning
    e_p of 1.22 e_c learns on; 0.94 e_c asks for the check."""
    config = LearningConfig()
    e_p, learned = [5.39, 1.67, 1.34, 1.27, 1.22], [True, True, True, False, True]
    assert judge(e_p, learned, E_C, config).learn_next
    assert not judge([*e_p, 0.94], [*learned, True], E_C, config).learn_next


def test_the_slowest_matrix_row_skips_the_checks_that_failed() -> None:
    """Measured on coman_arm's 3-D 1 s up 10 cm reach: 8 executions (the 1.5 e_c rule took
    10, three failed checks; the paper's rule 7). The checks change no weights, so its learning
    executions read the same e_p under every rule: only the failed checks differ."""
    robot = load_robot("coman_arm")
    (movement,) = [m for m in movements() if m.name == "3-D 1 s up 10 cm"]
    rows = {
        below: run_matrix(robot, [movement], config=LearningConfig(check_below=below))[0]
        for below in (1.0, 1.5)
    }
    rule, paper = rows[1.5].result, rows[1.0].result
    assert rule.converged and paper.converged
    assert rule.executions == 8  # measured; 10 before the rule
    assert paper.executions == 7  # the paper's: 6 learning + the check
    assert [t.e_p for t in rule.trace if t.learned] == [t.e_p for t in paper.trace if t.learned]
    failed = [t for t in rule.trace if not t.learned and not t.met]
    assert len(failed) == 1  # the first check, predicted from 1 / check_below
