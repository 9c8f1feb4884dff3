"""Start anywhere reachable (issue 22): the start posture by IK, executions that start there
on both engines, the posture spring of eq. 7 that holds it, and a reach learned from it."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning.demos import min_jerk_demo, reach_dmp
from server.learning.dmp import Dmp
from server.learning.impedance import nullspace_projector
from server.learning.kinematics import JOINT_MARGIN_RAD, DlsTracker, solve_position_ik
from server.learning.learner import LearningConfig, learn
from server.learning.params import learning_gains
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan, plans_for
from server.learning.workspace import START_TOLERANCE_M, start_posture
from tests.utils import hand_written_loop, iiwa_or_skip

#: Starts 3-8 cm from home in six directions; all inside both arms' workspaces.
OFFSETS_M = [
    (0.03, 0.0, 0.0),
    (0.0, -0.05, 0.0),
    (0.0, 0.0, 0.08),
    (-0.05, 0.0, 0.0),
    (0.0, 0.05, 0.0),
    (0.04, -0.04, -0.04),
]


@pytest.fixture(scope="module", params=["coman_arm", "iiwa14"])
def robot(request):
    return load_robot("coman_arm") if request.param == "coman_arm" else iiwa_or_skip()


def _reach_from(robot, start_offset_m, offset_m, duration_s: float = 1.0) -> Dmp:
    """A min-jerk reach by ``offset_m`` that starts ``start_offset_m`` away from home."""
    start = robot.home_ee_position_m() + np.asarray(start_offset_m)
    return Dmp.fit(*min_jerk_demo(start, start + np.asarray(offset_m), duration_s))


def test_start_postures_reach_within_tolerance_inside_the_limits(robot) -> None:
    home_ee = robot.home_ee_position_m()
    lo, hi = robot.model.jnt_range.T
    tracker = DlsTracker(robot)
    for offset in OFFSETS_M:
        target = home_ee + np.asarray(offset)
        posture = start_posture(robot, target)
        assert posture.reached, posture.failure
        q = posture.qpos
        # measured: 2e-8 to 9e-8 m on coman_arm, below 1e-8 m on iiwa14 (1-12 iterations)
        assert np.linalg.norm(robot.ee_position_m(q) - target) < START_TOLERANCE_M  # 0.1 mm
        assert np.all(q - lo >= JOINT_MARGIN_RAD - 1e-12) and np.all(hi - q >= JOINT_MARGIN_RAD)
        # Redundancy resolved toward home: q - home has (almost) no self-motion component, so
        # no posture of the same end effector nearby is closer to home. Measured <= 3 %.
        _, J = tracker.evaluate(q)
        away = q - robot.home_qpos
        assert np.linalg.norm(nullspace_projector(J) @ away) < 0.05 * np.linalg.norm(away)
        np.testing.assert_array_equal(start_posture(robot, target).qpos, q)  # deterministic


def test_a_start_at_home_is_the_home_posture(robot) -> None:
    """Within the tolerance of the home end effector the start posture is home, bit for bit:
    a movement demonstrated from home runs exactly as it did before start postures."""
    near = robot.home_ee_position_m() + np.array([5e-5, -3e-5, 2e-5])  # 62 um away
    posture = start_posture(robot, near)
    assert posture.reached and posture.iterations == 0
    np.testing.assert_array_equal(posture.qpos, robot.home_qpos)


def test_an_unreachable_start_says_how_far_and_why(robot) -> None:
    far = robot.home_ee_position_m() + np.array([2.0, 0.0, 0.0])  # 2 m: beyond either arm
    posture = start_posture(robot, far)
    assert not posture.reached and posture.failure is not None
    assert posture.failure.index == 0
    assert posture.failure.reason in ("joint_limit", "singular", "out_of_reach")
    assert posture.failure.error_m > 1.0  # m: the arm ends more than a metre short
    assert "out of reach by" in posture.failure.message()
    with pytest.raises(ValueError, match="y0: the start cannot be reached: sample 0"):
        posture.require()


def test_engines_follow_the_hand_written_loop_from_a_start_posture(robot) -> None:
    """Both backends against the loop written out in the test (tests/utils.py), started at
    rest at an IK posture 5 cm from home: same path to 1e-9 m, same weights to 1e-9 N m;
    the first recorded posture is the start posture, bit for bit."""
    (plan,) = plans_for(
        robot, [_reach_from(robot, (0.0, -0.05, 0.0), (0.08, 0.0, 0.0))], from_start=True
    )
    assert plan.q0_rad is not None
    gains = learning_gains(robot)
    w0 = np.random.default_rng(1).normal(0.0, 0.5, (robot.dof, plan.n_basis))
    expected_p, expected_w, _ = hand_written_loop(robot, plan, gains, w0, lam=0.995, p0=1.0)
    for backend in ("exact", "reference"):
        with make_engine(robot, backend) as engine:
            regression = RecursiveRegression(w0, P0=1.0, lam=0.995)
            (record,) = engine.run([plan], [regression], [True])
        assert np.abs(record.p_m - expected_p).max() < 1e-9, backend  # m
        assert np.abs(regression.w - expected_w).max() < 1e-9, backend  # N m
        np.testing.assert_array_equal(record.qpos[0], plan.q0_rad)
        assert np.linalg.norm(record.p_m[0] - plan.p_d_m[0]) < START_TOLERANCE_M


def test_a_home_start_is_bit_identical_to_no_start_posture(robot) -> None:
    """q0 = home given explicitly runs exactly what a plan without a start posture runs (the
    home keyframe), on both engines: the same e_p and weights to the last bit."""
    dmp = reach_dmp(robot, np.array([0.1, 0.05, 0.0]))
    plans = [ExecutionPlan(dmp, robot.timestep_s, q0_rad=q0) for q0 in (None, robot.home_qpos)]
    for backend in ("exact", "reference"):
        with make_engine(robot, backend) as engine:
            default, home = (
                learn(engine, [p], config=LearningConfig(max_iterations=2))[0] for p in plans
            )
        assert [log.e_p for log in default.trace] == [log.e_p for log in home.trace], backend
        np.testing.assert_array_equal(default.tp.w, home.tp.w)


def test_plans_with_different_start_postures_share_a_batch(robot) -> None:
    dmps = [
        reach_dmp(robot, np.array([0.1, 0.0, 0.0])),
        _reach_from(robot, (0.0, 0.0, 0.08), (0.0, 0.1, 0.0)),
    ]
    plans = plans_for(robot, dmps, from_start=True)
    with make_engine(robot) as engine:
        together = engine.execute(plans, [p.zero_tp(robot.dof) for p in plans])
        alone = [engine.execute([p], [p.zero_tp(robot.dof)])[0] for p in plans]
    for a, b, plan in zip(together, alone, plans, strict=True):
        assert np.abs(a.p_m - b.p_m).max() < 1e-12  # m
        np.testing.assert_array_equal(
            a.qpos[0], robot.home_qpos if plan.q0_rad is None else plan.q0_rad
        )


def test_the_posture_spring_holds_the_start_posture_not_home() -> None:
    """iiwa14 (K_q = 50 N m/rad) holding its home end effector for 2 s at a posture turned
    0.4 rad along its self-motion: the spring toward the start keeps the arm there (gravity
    moves it 0.13 rad); toward home, as before start postures, it swings back to home."""
    robot = iiwa_or_skip()
    home_ee = robot.home_ee_position_m()
    turned = robot.home_qpos + np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    q0 = solve_position_ik(robot, home_ee, q_init=turned, q_rest=turned).qpos
    assert np.linalg.norm(q0 - robot.home_qpos) > 0.35  # rad: measured 0.40
    hold = Dmp.fit(*min_jerk_demo(home_ee, home_ee, 2.0))
    plan = ExecutionPlan(hold, robot.timestep_s, q0_rad=q0)
    with make_engine(robot) as engine:
        (record,) = engine.execute([plan], [plan.zero_tp(robot.dof)])
    w0 = np.zeros((robot.dof, plan.n_basis))
    _, _, toward_home = hand_written_loop(
        robot, plan, learning_gains(robot), w0, lam=0.995, p0=1.0, q_rest=robot.home_qpos
    )
    _, J = DlsTracker(robot).evaluate(q0)
    N = nullspace_projector(J)
    kept = np.linalg.norm((record.qpos - q0) @ N.T, axis=1).max()  # self-motion [rad]
    swung = np.linalg.norm((toward_home - q0) @ N.T, axis=1).max()
    assert kept < 0.5 * swung, (kept, swung)  # measured 0.13 and 0.40 rad
    assert np.linalg.norm(toward_home[-1] - robot.home_qpos) < 0.15  # measured 0.08 rad
    assert np.linalg.norm(record.qpos[-1] - robot.home_qpos) > 0.3  # measured 0.50 rad


@pytest.mark.parametrize("start_offset_m", [(0.05, 0.0, 0.0), (0.0, -0.05, 0.0)])
def test_a_reach_from_5_cm_off_home_is_learned(robot, start_offset_m) -> None:
    """A 10 cm reach that starts 5 cm from the home end effector, learned to e_c (1 mm mean)
    from a zero TP, every execution from its IK start posture."""
    dmp = _reach_from(robot, start_offset_m, (0.0, 0.07, 0.07))
    (plan,) = plans_for(robot, [dmp], from_start=True)
    with make_engine(robot) as engine:
        (result,) = learn(engine, [plan], config=LearningConfig(mean_error_m=1e-3))
    assert result.converged, result.stop_reason
    assert result.final.mean_error_m < 1e-3  # m: e_c, with the TP fixed
    assert result.trace[0].mean_error_m > 3e-3  # m: the zero TP missed by 4.8-6.1 mm
    assert result.executions <= 5  # measured 3 on both robots (2 learning + the check)


def test_a_start_posture_that_does_not_fit_is_named() -> None:
    robot = load_robot("coman_arm")
    dmp = reach_dmp(robot, np.array([0.1, 0.0, 0.0]))
    plan = ExecutionPlan(dmp, robot.timestep_s, q0_rad=np.zeros(7))
    with make_engine(robot) as engine, pytest.raises(ValueError, match=r"plan\.q0_rad"):
        engine.execute([plan], [plan.zero_tp(robot.dof)])
    with pytest.raises(ValueError, match="q0_rad: contains NaN"):
        ExecutionPlan(dmp, robot.timestep_s, q0_rad=np.full(4, np.nan))
    far = _reach_from(robot, (1.0, 0.0, 0.0), (0.1, 0.0, 0.0))
    with pytest.raises(ValueError, match=r"dmps\.1: the start cannot be reached: sample 0"):
        plans_for(robot, [dmp, far], from_start=True)
