"""Eq. 7 controller: the site Jacobian against finite differences, the null-space projectors,
and the torque's composition."""

from __future__ import annotations

import os

import mujoco
import numpy as np
import pytest

from server.learning import InvalidInputError
from server.learning.controller import (
    ImpedanceController,
    mass_matrix,
    nullspace_projector,
    site_jacobian,
)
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
    end-effector force that a joint torque tau balances is (J^+)^T tau)."""
    rng = np.random.default_rng(11)
    for _ in range(5):
        data = _random_state(robot, rng)
        J = site_jacobian(robot.model, data, robot.ee_site_id)
        N = nullspace_projector(J)
        np.testing.assert_allclose(N, N.T, atol=1e-12)
        np.testing.assert_allclose(N @ N, N, atol=1e-10)
        tau_null = N @ rng.normal(0.0, 10.0, robot.model.nv)
        assert np.abs(np.linalg.pinv(J).T @ tau_null).max() < 1e-9  # N, i.e. zero force
        assert np.trace(N) == pytest.approx(robot.dof - 3, abs=1e-9)  # null-space dimension


def _ee_acceleration_from(robot: Robot, data: mujoco.MjData, tau_nm: np.ndarray) -> np.ndarray:
    """The end-effector acceleration caused by ``tau_nm`` alone, simulated by MuJoCo: the change
    of J q_ddot when tau is applied as motor controls (friction constraints off, so q_ddot is
    affine in tau)."""
    model = robot.model
    saved = model.opt.disableflags
    model.opt.disableflags = saved | mujoco.mjtDisableBit.mjDSBL_FRICTIONLOSS
    try:
        J = site_jacobian(model, data, robot.ee_site_id)
        data.ctrl[:] = 0.0
        mujoco.mj_forward(model, data)
        qacc_0 = data.qacc.copy()
        data.ctrl[:] = tau_nm
        mujoco.mj_forward(model, data)
        return np.asarray(J @ (data.qacc - qacc_0))
    finally:
        model.opt.disableflags = saved
        data.ctrl[:] = 0.0


def test_null_space_damping_does_not_accelerate_the_end_effector(robot: Robot) -> None:
    """Static test: at rest on target (e = e_dot = 0) with a joint velocity q_dot, the only
    torque left is the null-space damping -N K_n q_dot. With the dynamically consistent N it
    produces zero end-effector acceleration, measured through MuJoCo's forward dynamics."""
    rng = np.random.default_rng(5)
    gains = ImpedanceGains(kp_n_per_m=500.0, kd_ns_per_m=40.0, kn_nms_per_rad=5.0)
    controller = ImpedanceController(robot, gains, dynamically_consistent=True)
    for _ in range(5):
        data = _random_state(robot, rng)
        e, e_dot, _ = controller.task_error(robot.model, data, np.zeros(3), np.zeros(3))
        p, p_dot = -e, -e_dot  # track exactly where the arm is: the task term is zero
        tau = controller.torque(robot.model, data, p, p_dot, None)
        assert np.abs(tau).max() > 1e-2  # N m: the damping torque is not trivially zero
        p_ddot = _ee_acceleration_from(robot, data, tau)
        assert np.abs(p_ddot).max() < 1e-8  # m/s^2


def test_kinematic_projector_does_move_a_redundant_arm() -> None:
    """Why the test above needs the dynamically consistent N: the kinematic one, J M^-1 N != 0."""
    robot = load_robot("coman_arm")
    data = _random_state(robot, np.random.default_rng(2))
    J = site_jacobian(robot.model, data, robot.ee_site_id)
    N_kin = nullspace_projector(J)
    N_dyn = nullspace_projector(J, M=mass_matrix(robot.model, data))
    tau_0 = -5.0 * data.qvel
    assert np.abs(_ee_acceleration_from(robot, data, N_kin @ tau_0)).max() > 1e-3  # m/s^2
    assert np.abs(_ee_acceleration_from(robot, data, N_dyn @ tau_0)).max() < 1e-8


def test_torque_is_eq7(robot: Robot) -> None:
    """With K_n = 0 the torque is J^T F with F = K_p e + K_d e_dot; tau_f adds unchanged."""
    rng = np.random.default_rng(9)
    gains = ImpedanceGains(kp_n_per_m=800.0, kd_ns_per_m=60.0, kn_nms_per_rad=0.0)
    controller = ImpedanceController(robot, gains)
    data = _random_state(robot, rng)
    p_d, p_dot_d = rng.normal(0.0, 0.3, 3), rng.normal(0.0, 0.1, 3)
    e, e_dot, J = controller.task_error(robot.model, data, p_d, p_dot_d)
    np.testing.assert_allclose(e, p_d - data.site_xpos[robot.ee_site_id], atol=1e-15)
    tau = controller.torque(robot.model, data, p_d, p_dot_d, None)
    force_n = np.linalg.lstsq(J.T, tau, rcond=None)[0]
    np.testing.assert_allclose(force_n, 800.0 * e + 60.0 * e_dot, rtol=1e-9)
    tau_f = rng.normal(0.0, 3.0, robot.dof)
    with_tp = controller.torque(robot.model, data, p_d, p_dot_d, tau_f)
    np.testing.assert_allclose(with_tp - tau, tau_f, atol=1e-12)
    with pytest.raises(InvalidInputError):
        controller.torque(robot.model, data, p_d, p_dot_d, np.full(robot.dof, np.nan))


def test_acceleration_term_uses_the_measured_acceleration() -> None:
    """K_i e_ddot: J q_ddot + J_dot q_dot against central differences of p_dot = J q_dot."""
    robot = load_robot("coman_arm")
    model = robot.model
    data = _random_state(robot, np.random.default_rng(4))
    controller = ImpedanceController(robot, ImpedanceGains(500.0, 40.0, 0.0, ki=2.0))
    J = site_jacobian(model, data, robot.ee_site_id)
    p_ddot = controller.ee_acceleration(model, data, J)
    h = 1e-6

    def p_dot_at(sign: float) -> np.ndarray:
        shifted = mujoco.MjData(model)
        shifted.qpos[:] = data.qpos + sign * h * data.qvel
        shifted.qvel[:] = data.qvel + sign * h * data.qacc
        mujoco.mj_forward(model, shifted)
        return site_jacobian(model, shifted, robot.ee_site_id) @ shifted.qvel

    np.testing.assert_allclose(p_ddot, (p_dot_at(1.0) - p_dot_at(-1.0)) / (2 * h), atol=1e-5)
    base = ImpedanceController(robot, ImpedanceGains(500.0, 40.0, 0.0))
    p = data.site_xpos[robot.ee_site_id]
    tau_no_ki = base.torque(model, data, p, J @ data.qvel, None)
    tau_matched = controller.torque(model, data, p, J @ data.qvel, None, p_ddot_d=p_ddot)
    np.testing.assert_allclose(tau_matched, tau_no_ki, atol=1e-9)  # e_ddot = 0 adds nothing
    with pytest.raises(InvalidInputError) as info:
        controller.torque(model, data, p, J @ data.qvel, None)
    assert info.value.field == "p_ddot_d"
