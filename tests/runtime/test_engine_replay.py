"""cmpdb.runtime against the simulated engine: for the engine's own per-step inputs, the same
torques at every step and the same TP weights after each execution, to 1e-9 (issue 24).

The engine runs in MuJoCo with its step log; the runtime then replays that log (t, p,
p_dot, J, q, q_dot), two learning executions in a row, so eq. 11's covariances carry over
from one to the next as in the learner. Measured (max abs diff, torques and weights): 3e-15
on the CoMan arm, 4e-14 on the iiwa 14 (7 joints, null-space damping and posture spring);
at saturated motors 5e-14 with the anti-windup and 3e-13 without (weights 16x the limits).
"""

from __future__ import annotations

import numpy as np
import pytest

from cmpdb.runtime import DEFAULT_MAX_ERROR_M, CmpRuntime
from server.learning.demos import reach_dmp
from server.learning.learning_signal import LearningGains
from server.learning.params import learning_params
from server.learning.robots import load_robot
from server.learning.sim.plan import plans_for
from tests.runtime.replay import engine_then_runtime, replay

TOLERANCE = 1e-9  # [N m], torques and weights


def _assert_same(replayed) -> float:
    worst = 0.0
    for record, tau, w in zip(
        replayed.records, replayed.torques_nm, replayed.weights_nm, strict=True
    ):
        worst = max(
            worst,
            float(np.abs(tau - record.tau_total_nm).max()),
            float(np.abs(w - record.w_end).max()),
        )
    assert worst <= TOLERANCE
    # eq. 14 over the last execution, as the learner would stop on it
    last = replayed.records[-1]
    assert replayed.runtime.e_p_m == pytest.approx(last.e_p, rel=1e-12)
    assert replayed.runtime.steps == last.times_s.size
    return worst


@pytest.mark.parametrize("name", ["coman_arm", "iiwa14"])
def test_the_runtime_computes_the_engines_torques_and_weights(name: str) -> None:
    robot = load_robot(name)
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.14, 0.0, 0.0])])
    replayed = engine_then_runtime(robot, plan, learning_params(robot))
    _assert_same(replayed)
    first, second = replayed.records
    assert second.e_p < 0.5 * first.e_p  # it learned: the check is not on a still TP
    assert not np.array_equal(replayed.weights_nm[0], replayed.weights_nm[1])
    # a new runtime (another process) given the weights and P after the first execution
    # runs the second as the engine did
    later = CmpRuntime(
        plan.dmp,
        tau_max_nm=robot.torque_limit_nm,
        gains=replayed.runtime.gains,
        w0_nm=replayed.weights_nm[0],
        covariance=replayed.covariances[0],
    )
    tau = replay(later, replayed.log, plan, 1)
    assert np.abs(tau - second.tau_total_nm).max() <= TOLERANCE
    assert np.abs(later.w_nm - second.w_end).max() <= TOLERANCE
    # the watchdog's default bound is far above a first execution's error (zero TP):
    # measured 9.9 mm (CoMan) and 10.6 mm (iiwa 14)
    assert replayed.max_errors_m[0] < DEFAULT_MAX_ERROR_M / 5


def test_the_same_with_the_gain_floor() -> None:
    # The opt-in (docs/decisions/execution-gain-floor.md): the engine lifts its step gains, the
    # runtime scales psi / Q by the same per-basis factor, formed before each execution. From
    # P_0 the first execution is above the floor; the second is lifted. Measured: 4e-15 N m
    # apart (torques and weights), the second execution's weights 0.21 N m from the plain ones.
    robot = load_robot("coman_arm")
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.14, 0.0, 0.0])])
    floored = engine_then_runtime(robot, plan, learning_params(robot, gain_floor=True))
    worst = _assert_same(floored)
    plain = engine_then_runtime(robot, plan, learning_params(robot))
    assert floored.runtime.gains.gain_floor and not plain.runtime.gains.gain_floor
    np.testing.assert_array_equal(floored.weights_nm[0], plain.weights_nm[0])
    lifted = float(np.abs(floored.weights_nm[1] - plain.weights_nm[1]).max())
    assert lifted > 1e3 * max(worst, 1e-12)  # N m: the floor acted, far above the agreement


@pytest.mark.parametrize("anti_windup", [True, False])
def test_the_same_at_saturated_motors(anti_windup: bool) -> None:
    # 10x the learning gains and 10 kg in the hand: eq. 7 + 8 ask for torques the motors
    # cannot give (measured: 122 steps past a limit, up to 1.03x, with the rule on), so the
    # motors' clamp and the anti-windup (eps cut, weights clipped) both act.
    robot = load_robot("coman_arm")
    params = learning_params(robot, anti_windup=anti_windup)
    strong = LearningGains(10 * params.alpha_t, 10 * params.beta_t)
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.14, 0.0, 0.0])])
    replayed = engine_then_runtime(
        robot, plan, params, learning=strong, payload_kg=10.0, max_error_m=1.0
    )
    _assert_same(replayed)
    commanded = replayed.log.stack("tau")[:, 0]
    assert int((np.abs(commanded) > robot.torque_limit_nm).sum()) > 10  # saturated


def test_the_step_log_leaves_the_engine_as_it_was() -> None:
    # The log wraps the stepper once; the loop and its numbers are the same without it.
    # A log always runs the numpy loop, so the run without one does too (native=False): the
    # compiled loop agrees to rounding only (tests/learning/test_native_core.py).
    from server.learning.rls import RecursiveRegression
    from server.learning.sim.engine import PerStepEngine
    from server.learning.sim.plant import ImpedancePlant
    from server.learning.sim.step_log import StepLog

    robot = load_robot("coman_arm")
    params = learning_params(robot)
    (plan,) = plans_for(robot, [reach_dmp(robot, [0.0, 0.1, 0.05])])
    records = []
    for log in (None, StepLog()):
        engine = PerStepEngine(
            ImpedancePlant(robot, robot.gains["low"]), params.gains, step_log=log, native=False
        )
        regression = RecursiveRegression(np.zeros((robot.dof, 30)), lam=params.lam)
        records.append(engine.run([plan], [regression], [True])[0])
        if log is not None:
            assert len(log.tau) == plan.n_steps
            assert np.array_equal(
                np.clip(log.stack("tau")[:, 0], -robot.torque_limit_nm, robot.torque_limit_nm),
                records[-1].tau_total_nm,
            )
    assert np.array_equal(records[0].tau_total_nm, records[1].tau_total_nm)
    assert np.array_equal(records[0].w_end, records[1].w_end)
