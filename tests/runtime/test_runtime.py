"""cmpdb.runtime on its own: loading an export, bad input, the watchdog, the motors' limits,
times off the control grid, and its pieces against the core's (eq. 7, 8, 14)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from cmpdb.runtime import (
    CmpRuntime,
    NonFiniteInputError,
    RuntimeGains,
    WatchdogError,
    nullspace,
    reference,
)
from server.learning.demos import reach_dmp
from server.learning.errors import InvalidInputError
from server.learning.impedance import PINV_DAMPING_M2, ImpedanceLaw
from server.learning.learning_signal import LearningGains
from server.learning.params import learning_params
from server.learning.robots import load_robot
from server.learning.sim.plan import plan_steps, plans_for

GAINS = RuntimeGains(3000.0, 300.0, 10.0, 2100.0, 1050.0, kq_nm_per_rad=50.0, lam=0.999)
LIMITS = np.array([320.0, 320.0, 176.0, 176.0, 110.0, 40.0, 40.0])
RNG = np.random.default_rng(24)


@pytest.fixture(scope="module")
def iiwa():
    return load_robot("iiwa14")


@pytest.fixture(scope="module")
def plan(iiwa):
    (plan,) = plans_for(iiwa, [reach_dmp(iiwa, [0.14, 0.0, 0.0])])
    return plan


def _runtime(plan, **kwargs) -> CmpRuntime:
    kwargs.setdefault("gains", GAINS)
    kwargs.setdefault("tau_max_nm", LIMITS)
    return CmpRuntime(plan.dmp, **kwargs)


def _state(plan, k: int = 0):
    """Inputs near the desired motion at step k: (t, p, p_dot, J, q, q_dot)."""
    J = RNG.normal(size=(3, 7)) * 0.3
    p = plan.p_d_m[k] + RNG.normal(size=3) * 1e-3
    return plan.times_s[k], p, plan.p_dot_d_m_s[k], J, RNG.normal(size=7), RNG.normal(size=7) * 0.1


def test_importing_the_runtime_loads_numpy_only() -> None:
    probe = (
        "import sys, cmpdb.runtime\n"
        "heavy = ('mujoco', 'scipy', 'sklearn', 'pydantic', 'fastapi', 'sqlalchemy', 'httpx',\n"
        "         'viser', 'server.api', 'server.jobs', 'db', 'web_viewer')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_pieces_it_keeps_apart_equal_the_cores() -> None:
    assert nullspace.PINV_DAMPING_M2 == PINV_DAMPING_M2
    for tau_s in (0.3, 1.0, 1.0005, 2.7, 10.0):
        assert reference.n_steps(tau_s, 1e-3) == plan_steps(tau_s, 1e-3)


def test_its_tables_are_the_plans(plan) -> None:
    ref = reference.Reference(plan.dmp, plan.dt_s, plan.n_basis, plan.alpha_s)
    assert ref.n_steps == plan.n_steps
    assert np.array_equal(ref.desired[:, :3], plan.p_d_m)
    assert np.array_equal(ref.desired[:, 3:6], plan.p_dot_d_m_s)
    assert np.array_equal(ref.psi_normalized, plan.psi_normalized)
    # between samples: the bases at s(t), as the core's basis gives them
    t = 0.1234567
    psi_n, psi = ref.bases_at(t)
    s = np.exp(-plan.alpha_s * t / plan.tau_s)
    assert np.abs(psi_n - plan.basis.normalized(s)).max() < 1e-15
    raw = plan.basis.psi(s)
    assert np.array_equal(psi, np.where(raw >= 1e-10, raw, 0.0))


@pytest.mark.parametrize("singular", [False, True])
def test_one_step_is_eq_7_of_the_impedance_law(iiwa, plan, singular: bool) -> None:
    # The engines' ImpedanceLaw (batched, LU solve) against the runtime's step, TP zero, at
    # random states; ``singular``: J of rank 2 (an outstretched arm), where only the
    # damping keeps J J^T invertible (condition number 1e6 to 1e7), and two solvers differ
    # by that times float64's 1e-16. Measured: 6e-14 N m at most off the singularity; on
    # it 5e-8 N m, 1.1e-9 of the command.
    g = iiwa.gains["low"]
    law = ImpedanceLaw(g, iiwa.home_qpos, LIMITS * 1e3)  # no clip: compare the command
    gains = GAINS.with_(
        kp_n_per_m=g.kp_n_per_m,
        kd_ns_per_m=g.kd_ns_per_m,
        kn_nms_per_rad=g.kn_nms_per_rad,
        kq_nm_per_rad=g.kq_nm_per_rad,
    )
    worst = 0.0
    for k in range(0, 900, 90):
        t, p, p_dot, J, q, q_dot = _state(plan, k)
        if singular:
            J[2] = 2.0 * J[0] - J[1]
        q0 = RNG.normal(size=7)
        runtime = _runtime(plan, gains=gains, q_rest_rad=q0, learn=False, tau_max_nm=LIMITS * 1e3)
        runtime._t_prev = t - 1e-3  # mid-execution
        tau = runtime.step(t, p, p_dot, J, q, q_dot)
        e, e_dot = plan.p_d_m[k] - p, plan.p_dot_d_m_s[k] - p_dot
        learning = LearningGains(gains.alpha_t, gains.beta_t)
        want, _ = law.command(
            J[None],
            e[None],
            e_dot[None],
            q[None],
            q_dot[None],
            np.zeros((1, 7)),
            None,
            learning,
            q_rest_rad=q0[None],
        )
        scale = float(np.abs(want).max()) if singular else 1.0
        worst = max(worst, float(np.abs(tau - want[0]).max()) / scale)
    assert worst < (1e-8 if singular else 1e-9)


def test_k_i_uses_the_acceleration_of_the_step_before(iiwa, plan) -> None:
    # K_i != 0 (no shipped arm uses it): e_ddot = p_ddot_d - (p_dot - p_dot_prev) / dt, with
    # p_dot_prev = 0 before the first step, as the engine forms it.
    g = iiwa.gains["low"]
    law = ImpedanceLaw(
        type(g)(g.kp_n_per_m, g.kd_ns_per_m, 0.0, ki=2.0), iiwa.home_qpos, LIMITS * 1e3
    )
    gains = GAINS.with_(
        kp_n_per_m=g.kp_n_per_m,
        kd_ns_per_m=g.kd_ns_per_m,
        kn_nms_per_rad=0.0,
        kq_nm_per_rad=0.0,
        ki=2.0,
    )
    runtime = _runtime(plan, gains=gains, learn=False, tau_max_nm=LIMITS * 1e3)
    p_dot_prev = np.zeros(3)
    for k in (0, 1, 2):
        t, p, p_dot, J, q, q_dot = _state(plan, k)
        tau = runtime.step(t, p, p_dot, J, q, q_dot)
        e_ddot = plan.p_ddot_d_m_s2[k] - (p_dot - p_dot_prev) / plan.dt_s
        want = law.torque(
            J[None],
            (plan.p_d_m[k] - p)[None],
            (plan.p_dot_d_m_s[k] - p_dot)[None],
            q[None],
            q_dot[None],
            np.zeros((1, 7)),
            e_ddot[None],
        )
        assert np.abs(tau - want[0]).max() < 1e-9
        p_dot_prev = p_dot


def _export(plan, iiwa, tp_w=None, gains=True):
    from server.api.schemas.transfer import CmpExport
    from server.jobs.gains import gains_record

    params = learning_params(iiwa)
    record = gains_record(iiwa.gains["low"], params) if gains else None
    tp = None if tp_w is None else {"w": tp_w.tolist(), "tau_s": plan.tau_s, "alpha_s": 3.0}
    return CmpExport(
        schema_version=1,
        robot="iiwa14",
        name="reach",
        query_space="goal",
        query=[0.14, 0, 0],
        dmp=plan.dmp.to_dict(),
        tp=tp,
        gains=record,
        status="learned" if tp else "untrained",
    ).model_dump(mode="json")


def test_it_loads_the_export_as_dict_text_or_file(iiwa, plan, tmp_path) -> None:
    w = RNG.normal(size=(7, 30))
    data = _export(plan, iiwa, w)
    path = tmp_path / "cmp.json"
    path.write_text(json.dumps(data))
    runtimes = [
        CmpRuntime.from_export(source, tau_max_nm=iiwa.torque_limit_nm)
        for source in (data, json.dumps(data), path, str(path))
    ]
    params = learning_params(iiwa)
    for runtime in runtimes:
        assert np.array_equal(runtime.w_nm, w)
        assert runtime.gains.alpha_t == params.alpha_t and runtime.gains.lam == params.lam
        assert runtime.gains.kq_nm_per_rad == iiwa.gains["low"].kq_nm_per_rad
        assert runtime.gains.anti_windup is params.anti_windup
    inputs = _state(plan, 10)
    torques = [runtime.step(*inputs) for runtime in runtimes]
    assert all(np.array_equal(torques[0], tau) for tau in torques[1:])


def test_an_untrained_export_needs_gains_and_starts_from_zero(iiwa, plan) -> None:
    data = _export(plan, iiwa, gains=False)
    with pytest.raises(InvalidInputError) as caught:
        CmpRuntime.from_export(data, tau_max_nm=LIMITS)
    assert caught.value.field == "gains"
    runtime = CmpRuntime.from_export(data, tau_max_nm=LIMITS, gains=GAINS)
    assert np.array_equal(runtime.w_nm, np.zeros((7, 30)))
    with pytest.raises(InvalidInputError, match="schema_version"):
        CmpRuntime.from_export({**data, "schema_version": 2}, tau_max_nm=LIMITS, gains=GAINS)


def test_a_record_without_the_rule_learned_with_eq_10_as_written() -> None:
    record = {
        "kp_n_per_m": 500.0,
        "kd_ns_per_m": 40.0,
        "kn_nms_per_rad": 1.0,
        "learning_alpha_t": 300.0,
        "learning_beta_t": 150.0,
    }
    assert RuntimeGains.from_record(record).anti_windup is False
    assert RuntimeGains.from_record({**record, "learning_anti_windup": 1.0}).anti_windup
    assert RuntimeGains.from_record(record).gain_floor is False  # the opt-in: only when marked
    assert RuntimeGains.from_record({**record, "learning_gain_floor": 1.0}).gain_floor
    with pytest.raises(InvalidInputError) as caught:
        RuntimeGains.from_record({k: v for k, v in record.items() if k != "kp_n_per_m"})
    assert caught.value.field == "gains.kp_n_per_m"


@pytest.mark.parametrize("index", range(6))
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_or_inf_in_any_argument_is_named_and_changes_nothing(plan, index, bad) -> None:
    runtime, fresh = _runtime(plan), _runtime(plan)
    good = list(_state(plan, 0))
    if index == 0:
        args = [bad, *good[1:]]
    else:
        poisoned = np.array(good[index], dtype=float)
        poisoned.flat[RNG.integers(poisoned.size)] = bad
        args = [*good[:index], poisoned, *good[index + 1 :]]
    with pytest.raises(NonFiniteInputError) as caught:
        runtime.step(*args)
    assert caught.value.field == ("t_s", "p_m", "p_dot_m_s", "J", "q_rad", "q_dot_rad_s")[index]
    assert runtime.state == "ready"
    assert np.array_equal(runtime.step(*good), fresh.step(*good))  # as if never called
    assert np.array_equal(runtime.w_nm, fresh.w_nm)


def test_the_watchdog_ends_the_execution_and_names_error_and_bound(plan) -> None:
    runtime = _runtime(plan, max_error_m=0.02)
    t, p, p_dot, J, q, q_dot = _state(plan, 0)
    runtime.step(t, p, p_dot, J, q, q_dot)
    w = runtime.w_nm
    t1, p1, *rest = _state(plan, 1)
    with pytest.raises(WatchdogError) as caught:
        runtime.step(t1, p1 + np.array([0.0, 0.03, 0.0]), *rest)
    assert caught.value.bound_m == 0.02
    assert caught.value.error_m == pytest.approx(0.03, abs=0.005)
    assert "exceeds the bound max_error_m = 20.00 mm" in str(caught.value)
    assert runtime.state == "tripped" and np.array_equal(runtime.w_nm, w)  # learned nothing
    with pytest.raises(WatchdogError):
        runtime.step(*_state(plan, 2))
    runtime.new_execution()
    runtime.step(*_state(plan, 0))
    assert runtime.state == "running"


def test_the_command_is_clipped_to_the_motors_and_learning_respects_them(plan) -> None:
    runtime = _runtime(plan, max_error_m=1.0)
    t, p, p_dot, J, q, q_dot = _state(plan, 0)
    tau = runtime.step(t, p + 0.5, p_dot, J, q, q_dot)  # 0.5 m off: K_p e ~ 2.6 kN
    assert np.all(np.abs(tau) <= LIMITS)
    assert np.any(np.abs(tau) == LIMITS)
    for k in range(1, 300):  # a long push the motors cannot give: weights stay within them
        t, p, p_dot, J, q, q_dot = _state(plan, k)
        runtime.step(t, p + 0.5, p_dot, J, q, q_dot)
    assert np.all(np.abs(runtime.w_nm) <= LIMITS[:, None])
    assert np.abs(runtime.w_nm).max() > 0.0


def test_times_between_samples_interpolate_and_past_the_end_hold(plan) -> None:
    on_grid, near, between = _runtime(plan), _runtime(plan), _runtime(plan)
    t, p, p_dot, J, q, q_dot = _state(plan, 100)
    a = on_grid.step(t, p, p_dot, J, q, q_dot)
    b = near.step(t + 1e-12, p, p_dot, J, q, q_dot)  # a clock's rounding: the same sample
    assert np.array_equal(a, b)
    c = between.step(t + 0.5e-3, p, p_dot, J, q, q_dot)
    assert not np.array_equal(a, c) and between.steps == 1
    runtime = _runtime(plan)
    runtime.step(*_state(plan, plan.n_steps - 1))
    assert runtime.state == "running" and runtime.steps == 1
    w = runtime.w_nm
    t, p, p_dot, J, q, q_dot = _state(plan, plan.n_steps - 1)
    runtime.step(t + 0.5, plan.p_d_m[-1], p_dot, J, q, q_dot)
    assert runtime.state == "finished" and np.array_equal(runtime.w_nm, w)
    assert runtime.steps == 1  # eq. 14 counts the L steps of the execution only


def test_time_must_increase_within_an_execution(plan) -> None:
    runtime = _runtime(plan)
    state = _state(plan, 5)
    runtime.step(*state)
    with pytest.raises(InvalidInputError, match="must increase") as caught:
        runtime.step(*state)
    assert caught.value.field == "t_s"
    with pytest.raises(InvalidInputError, match=">= 0"):
        _runtime(plan).step(-1e-3, *state[1:])
    with pytest.raises(InvalidInputError) as caught:
        _runtime(plan).step(state[0], state[1], state[2], state[3][:, :6], *state[4:])
    assert caught.value.field == "J"
