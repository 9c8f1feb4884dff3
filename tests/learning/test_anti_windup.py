"""Anti-windup of eq. 10 at saturated motors (issue 25): the paper's method bit for bit without
saturation; with it, no weight past a motor's limit and no learning of undeliverable torque."""

from __future__ import annotations

import numpy as np
import pytest

from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig, learn
from server.learning.learning_signal import LearningGains
from server.learning.params import learning_params
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


def _learn(robot, plans, *, anti_windup: bool, learning=None, payload_kg=0.0, runs=4):
    with make_engine(
        robot, learning=learning, payload_kg=payload_kg, anti_windup=anti_windup
    ) as engine:
        return learn(engine, plans, config=LearningConfig(max_iterations=runs, mean_error_m=1e-9))


@pytest.mark.parametrize("robot_name", ["coman_arm", "iiwa14"])
def test_without_saturation_it_is_the_papers_method_bit_for_bit(robot_name) -> None:
    robot = load_robot(robot_name)
    plans = plans_for(robot, [reach_dmp(robot, [0.14, 0, 0]), reach_dmp(robot, [0, 0.1, 0.05])])
    on = _learn(robot, plans, anti_windup=True)
    off = _learn(robot, plans, anti_windup=False)
    for a, b in zip(on, off, strict=True):
        peak = max(
            float(np.abs(log.peak_torque_nm / robot.torque_limit_nm).max()) for log in b.trace
        )
        assert peak < 1.0  # no motor saturated: the rule never acted
        assert [log.e_p for log in a.trace] == [log.e_p for log in b.trace]
        assert np.array_equal(a.tp.w, b.tp.w)


def test_at_saturation_no_weight_passes_the_motor_limit(coman) -> None:
    # Learning gains 40x the default with 3 kg in the hand: eq. 13 asks for torques beyond
    # the motors. Measured: eq. 10 as written takes the weights to 148-170x the limits (and
    # the mean error to 183-307 mm); with the rule they stay within them (3.7-5.5 mm).
    default = learning_params(coman).gains
    fierce = LearningGains(40 * default.alpha_t, 40 * default.beta_t)
    plans = plans_for(coman, [reach_dmp(coman, [0.14, 0, 0])])
    (windup,) = _learn(coman, plans, anti_windup=False, learning=fierce, payload_kg=3.0)
    (guarded,) = _learn(coman, plans, anti_windup=True, learning=fierce, payload_kg=3.0)
    limit = coman.torque_limit_nm[:, None]
    written = max(float((np.abs(log.tp.w) / limit).max()) for log in windup.trace[1:])
    assert written > 1.5  # eq. 10 as written learns torques no motor can give
    for log in guarded.trace:
        assert np.all(np.abs(log.tp.w) <= limit)  # never past a motor's limit
    assert np.all(np.abs(guarded.tp.w) <= limit)
