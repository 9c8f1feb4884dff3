"""The learning matrix's slow cases, the movements' reachability, and demonstrations whose
sampling never reaches the simulation."""

from __future__ import annotations

import numpy as np
import pytest

from server.experiments.matrix import Movement, movements, run_matrix
from server.experiments.reachability import reachable
from server.learning.errors import InvalidInputError
from server.learning.path_check import check_path
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan
from tests.utils import iiwa_or_skip

pytestmark = pytest.mark.slow  # learns the matrix's movements: not in make test-fast

BY_NAME = {m.name: m for m in movements()}
#: The slowest rows of `make bench`'s learning matrix and their measured executions (the
#: fixed-TP checks included): coman_arm 8, 7, 5, 6, 5; iiwa14 3-4 (its maximum is 4).
SLOW = {
    "coman_arm": (
        "3-D 1 s up 10 cm",
        "reach 1 s y -14 cm",
        "demo 250 Hz 2 s",
        "payload 1.5 kg 1 s",
        "reach 1.5 s 25 cm",
    ),
    "iiwa14": ("payload 1.5 kg 1 s", "reach 1.5 s 25 cm", "demo non-uniform 1 s"),
}
MAX_EXECUTIONS = {"coman_arm": 13, "iiwa14": 6}


@pytest.mark.parametrize("name", ["coman_arm", "iiwa14"])
def test_slow_matrix_movements_converge(name: str) -> None:
    robot = load_robot(name) if name == "coman_arm" else iiwa_or_skip()
    rows = run_matrix(robot, [BY_NAME[m] for m in SLOW[name]])
    for row in rows:
        result = row.result
        assert result.converged, f"{row.movement.name}: {result.stop_reason}"
        assert result.executions <= MAX_EXECUTIONS[name], row.movement.name
        assert result.final.mean_error_m < 1e-3  # e_c: 1 mm mean, TP fixed
        assert result.trace[0].mean_error_m > 2.5e-3  # it had something to learn


def test_every_matrix_movement_is_reachable_and_a_far_one_is_not() -> None:
    coman = load_robot("coman_arm")
    for movement in movements():
        plan = movement.plan(coman)
        assert reachable(coman, plan.p_d_m), movement.name
        assert check_path(coman, plan.p_d_m, plan.start_qpos(coman)).reachable, movement.name
    # 25 cm diagonally forward needs coman's elbow straighter than its limit.
    far = Movement("far", (0.15, 0.2, 0.0), duration_s=1.5)
    path = ExecutionPlan(far.dmp(coman), coman.timestep_s).p_d_m
    assert not reachable(coman, path)
    check = check_path(coman, path, coman.home_qpos)
    assert check.failure is not None and check.failure.reason == "singular"
    assert 0.3 * len(path) < check.failure.index < len(path)  # measured: sample 990 of 1500


def test_every_matrix_movement_is_reachable_on_iiwa14() -> None:
    robot = iiwa_or_skip()
    for movement in movements():
        plan = movement.plan(robot)
        assert check_path(robot, plan.p_d_m, plan.start_qpos(robot)).reachable, movement.name


@pytest.mark.parametrize("name", ["coman_arm", "iiwa14"])
def test_movements_that_start_away_from_home_converge(name: str) -> None:
    """The rows that start 3, 5 and 8 cm from home (+x, -y, +z): each learned from its IK
    start posture, measured in 3 executions on both robots (2 learning + the check)."""
    robot = load_robot(name) if name == "coman_arm" else iiwa_or_skip()
    away = [m for m in movements() if any(m.start_m)]
    assert len(away) == 3
    for movement in away:
        offset_mm = np.linalg.norm(movement.start_m) * 1e3
        assert 30.0 - 1e-9 <= offset_mm <= 80.0 + 1e-9, movement.name
        plan = movement.plan(robot)
        assert not np.array_equal(plan.start_qpos(robot), robot.home_qpos)
    rows = run_matrix(robot, away)
    for row in rows:
        result = row.result
        assert result.converged, f"{row.movement.name}: {result.stop_reason}"
        assert result.executions <= 4, row.movement.name  # the matrix's median goal
        assert result.final.mean_error_m < 1e-3  # e_c: 1 mm mean, TP fixed
        assert result.trace[0].mean_error_m > 2.5e-3  # it had something to learn


def test_demonstration_sampling_never_reaches_the_simulation() -> None:
    """100 Hz, 1 kHz and jittered demonstrations of one movement give plans at the model's
    1 ms step with the same L and nearly the same path; a plan at another step is refused."""
    robot = load_robot("coman_arm")
    base = Movement("m", (0.1, 0.05, 0.0))
    plans = [
        ExecutionPlan(Movement("m", base.offset_m, rate_hz=rate, jitter=j).dmp(robot), 0.001)
        for rate, j in ((100.0, 0.0), (1000.0, 0.0), (400.0, 0.4))
    ]
    assert {plan.n_steps for plan in plans} == {1000}
    for plan in plans[1:]:
        assert np.abs(plan.p_d_m - plans[0].p_d_m).max() < 5e-4  # m: the fits agree
    coarse = ExecutionPlan(plans[0].dmp, 0.01)
    with make_engine(robot) as engine, pytest.raises(InvalidInputError) as info:
        engine.execute([coarse], [coarse.zero_tp(robot.dof)])
    assert info.value.field == "plan.dt_s"


def test_two_disagreeing_demonstrations_are_one_centimetre_apart() -> None:
    home = load_robot("coman_arm").home_ee_position_m()
    for movement in (m for m in movements() if m.disagree_m > 0.0):
        (t_a, y_a), (t_b, y_b) = movement.demonstrations(home)
        assert t_a[-1] == pytest.approx(0.9 * movement.duration_s)
        assert t_b[-1] == pytest.approx(1.1 * movement.duration_s)
        # At mid-time (aligned): 1 cm apart, up to the noise of both samples.
        gap = np.linalg.norm(y_a[t_a.size // 2] - y_b[t_b.size // 2])
        assert gap == pytest.approx(movement.disagree_m, abs=5 * max(movement.noise_m, 1e-4))


@pytest.mark.parametrize("name", ["coman_arm", "iiwa14"])
def test_noisy_and_disagreeing_demonstrations_converge(name: str) -> None:
    """The rows of recordings with 0.2-1 mm of noise and of two demonstrations 1 cm apart,
    learned with the defaults. Measured: coman_arm 3-6 executions, iiwa14 3 each."""
    robot = load_robot(name) if name == "coman_arm" else iiwa_or_skip()
    chosen = [m for m in movements() if m.noise_m > 0.0 or m.disagree_m > 0.0]
    assert len(chosen) == 5
    for row in run_matrix(robot, chosen):
        result = row.result
        assert result.converged, f"{row.movement.name}: {result.stop_reason}"
        assert result.executions <= MAX_EXECUTIONS[name], row.movement.name
        assert result.final.mean_error_m < 1e-3  # e_c: 1 mm mean, TP fixed
        assert result.trace[0].mean_error_m > 2.5e-3  # it had something to learn
