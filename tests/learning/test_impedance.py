"""Eq. 7 controller: the site Jacobian against finite differences, the null-space projector,
the torque's composition, saturation and the acceleration term."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from server.learning import InvalidInputError
from server.learning.impedance import PINV_DAMPING_M2, ImpedanceLaw, nullspace_projector
from server.learning.kinematics import site_jacobian
from server.learning.learning_signal import LearningGains, learning_signal
from server.learning.robots import ImpedanceGains, Robot, load_robot

FD_STEP_RAD = 1e-6
#: Central differences: truncation ~h^2 * |d3p| ~ 1e-12, round-off ~1e-16 / h ~ 1e-10.
JACOBIAN_TOL_M_PER_RAD = 1e-7


@pytest.fixture(params=["coman_arm", "iiwa14"])
def robot(request: pytest.FixtureRequest) -> Robot:
    local_run = os.environ.get("CI") != "true"
    if request.param == "iiwa14" and not os.environ.get("MENAGERIE_ROOT") and local_run:
        pytest.skip("MENAGERIE_ROOT unset (make test sets it to ../shared/menagerie)")
    return load_robot(request.param)


def _random_state(robot: Robot, rng: np.random.Generator) -> mujoco.MjData:
    """A posture well inside the limits with a random velocity, mj_forward evaluated."""
    model = robot.model
    lo, hi = model.jnt_range.T
    data = mujoco.MjData(model)
    data.qpos[:] = lo + (hi - lo) * rng.uniform(0.15, 0.85, model.nq)
    data.qvel[:] = rng.normal(0.0, 0.5, model.nv)
    mujoco.mj_forward(model, data)
    return data


def _site_pos(robot: Robot, qpos: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(robot.model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(robot.model, data)
    return data.site_xpos[robot.ee_site_id].copy()


def test_site_jacobian_matches_central_differences(robot: Robot) -> None:
    rng = np.random.default_rng(7)
    for _ in range(5):
        data = _random_state(robot, rng)
        J = site_jacobian(robot.model, data, robot.ee_site_id)
        J_fd = np.zeros_like(J)
        for j in range(robot.model.nv):
            step = np.zeros(robot.model.nv)
            step[j] = FD_STEP_RAD
            p_plus = _site_pos(robot, data.qpos + step)
            p_minus = _site_pos(robot, data.qpos - step)
            J_fd[:, j] = (p_plus - p_minus) / (2 * FD_STEP_RAD)
        assert np.abs(J - J_fd).max() < JACOBIAN_TOL_M_PER_RAD


def test_kinematic_projector_exerts_no_static_task_force(robot: Robot) -> None:
    """N = I - J^T (J^+)^T: symmetric, idempotent, J N = 0, and (J^+)^T N tau = 0 (the static
    end-effector force that a joint torque tau balances is (J^+)^T tau). J^+ is damped by
    d = PINV_DAMPING_M2, so each identity holds to ~d / sigma_min^2 of J."""
    rng = np.random.default_rng(11)
    for _ in range(5):
        data = _random_state(robot, rng)
        J = site_jacobian(robot.model, data, robot.ee_site_id)
        N = nullspace_projector(J)
        sigma_min = np.linalg.svd(J, compute_uv=False).min()
        tol = 4.0 * PINV_DAMPING_M2 / sigma_min**2
        np.testing.assert_allclose(N, N.T, atol=1e-12)
        np.testing.assert_allclose(N @ N, N, atol=tol)
        np.testing.assert_allclose(N, np.eye(robot.dof) - np.linalg.pinv(J) @ J, atol=tol)
        tau = rng.normal(0.0, 10.0, robot.model.nv)
        force = np.linalg.pinv(J).T @ (N @ tau)
        assert np.abs(force).max() < tol * np.abs(tau).max() / sigma_min  # ~zero force
        assert np.trace(N) == pytest.approx(robot.dof - 3, abs=3 * tol)  # null-space dimension


def _law(robot: Robot, gains: ImpedanceGains) -> ImpedanceLaw:
    return ImpedanceLaw(gains, robot.home_qpos, robot.torque_limit_nm)


def test_torque_is_eq7(robot: Robot) -> None:
    """tau = J^T (K_p e + K_d e_dot) + N (K_q (q_home - q) - K_n q_dot) + tau_f, term by term,
    with N the damped kinematic projector; a null-space torque exerts no end-effector force."""
    rng = np.random.default_rng(9)
    gains = ImpedanceGains(800.0, 60.0, kn_nms_per_rad=3.0, kq_nm_per_rad=7.0)
    law = _law(robot, gains)
    data = _random_state(robot, rng)
    J = site_jacobian(robot.model, data, robot.ee_site_id)
    e, e_dot = rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.05, 3)
    tau_f = rng.normal(0.0, 1.0, robot.dof)
    q, q_dot = data.qpos.copy(), data.qvel.copy()
    tau = law.torque(J[None], e[None], e_dot[None], q[None], q_dot[None], tau_f[None])[0]
    # N with the damped pseudo-inverse J^+ = J^T (J J^T + d I)^-1, written out here
    N = np.eye(robot.dof) - J.T @ np.linalg.inv(J @ J.T + PINV_DAMPING_M2 * np.eye(3)) @ J
    null = N @ (7.0 * (robot.home_qpos - q) - 3.0 * q_dot)
    expected = J.T @ (800.0 * e + 60.0 * e_dot) + null + tau_f
    np.testing.assert_allclose(tau, expected, rtol=1e-9, atol=1e-12)
    # eq. 13 shares the product with J^T in ``command``
    learning = LearningGains(alpha_t=200.0, beta_t=100.0)
    _, eps = law.command(
        J[None], e[None], e_dot[None], q[None], q_dot[None], tau_f[None], learning=learning
    )
    assert eps is not None
    np.testing.assert_allclose(eps[0], J.T @ (200.0 * e + 100.0 * e_dot), rtol=1e-12)
    np.testing.assert_allclose(
        eps, learning_signal(J[None], e[None], e_dot[None], learning), rtol=1e-12
    )


def test_motors_saturate_the_total_command(robot: Robot) -> None:
    law = _law(robot, robot.gains["low"])
    data = _random_state(robot, np.random.default_rng(3))
    J = site_jacobian(robot.model, data, robot.ee_site_id)[None]
    big_e = np.full((1, 3), 10.0)  # 10 m of error: far past every motor's limit
    tau = law.torque(
        J, big_e, 0 * big_e, data.qpos[None], data.qvel[None], np.zeros((1, robot.dof))
    )
    assert np.all(np.abs(tau[0]) <= robot.torque_limit_nm)
    assert np.any(np.isclose(np.abs(tau[0]), robot.torque_limit_nm))


def test_acceleration_term_is_implemented_not_ignored() -> None:
    """K_i multiplies the acceleration error: it adds J^T K_i e_ddot; without e_ddot the
    command is refused, naming the field."""
    robot = load_robot("coman_arm")
    data = _random_state(robot, np.random.default_rng(4))
    J = site_jacobian(robot.model, data, robot.ee_site_id)[None]
    args = (
        np.full((1, 3), 1e-3),
        np.zeros((1, 3)),
        data.qpos[None],
        data.qvel[None],
        np.zeros((1, robot.dof)),
    )
    e_ddot = np.array([[0.5, -0.2, 0.1]])
    with_ki = _law(robot, ImpedanceGains(500.0, 40.0, 0.0, ki=2.0))
    without = _law(robot, ImpedanceGains(500.0, 40.0, 0.0))
    difference = with_ki.torque(J, *args, e_ddot) - without.torque(J, *args)
    np.testing.assert_allclose(difference[0], J[0].T @ (2.0 * e_ddot[0]), atol=1e-12)
    with pytest.raises(InvalidInputError) as info:
        with_ki.torque(J, *args)
    assert info.value.field == "e_ddot_m_s2"


def test_engine_learns_with_k_i() -> None:
    """The engines feed K_i the backward-difference acceleration (the acceleration of step k
    is not known before its torque): a reach still learns. K_i = 0.2 N s^2/m; 1.0 already
    destabilizes coman_arm's low-gain loop through that one-step delay (measured)."""
    from server.learning.demos import reach_dmp
    from server.learning.learner import LearningConfig, learn
    from server.learning.sim.factory import make_engine
    from server.learning.sim.plan import plans_for

    robot = load_robot("coman_arm")
    low = robot.gains["low"]
    gains = ImpedanceGains(low.kp_n_per_m, low.kd_ns_per_m, low.kn_nms_per_rad, ki=0.2)
    plans = plans_for(robot, [reach_dmp(robot, [0.0, 0.1, 0.0])])
    with make_engine(robot, gains=gains) as engine:
        (result,) = learn(engine, plans, config=LearningConfig(mean_error_m=1e-3))
    assert result.converged, result.stop_reason
