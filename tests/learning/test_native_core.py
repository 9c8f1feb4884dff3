"""The compiled per-step loop (server/learning/native) against the numpy loop it replaces.

Both run the exact engine's loop (eq. 7, eq. 8, eq. 10 with eq. 11's gains, eq. 13) on the
``batch`` backend; over learning runs of several executions they must agree to 1e-9 in the
weights W [N m], the positions [m] and postures [rad] (measured: 1e-13 to 2e-12 N m in W;
1e-10 with K_i, whose e_ddot divides by dt), so the core is the numpy path up to rounding,
not an approximation of it (docs/decisions/native-loop.md).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from server.experiments.hammer import strike_dmp
from server.experiments.reach import reach_offsets_m
from server.learning import native
from server.learning.demos import min_jerk_demo, reach_dmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.params import learning_gains
from server.learning.rls import RecursiveRegression
from server.learning.robots import load_robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan, plans_for
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.step_log import StepLog
from tests.utils import build_failure, iiwa_or_skip

TOL = 1e-9  # W [N m], p [m], q [rad]


_UNBUILT = build_failure(native)
pytestmark = pytest.mark.skipif(
    _UNBUILT is not None, reason=f"the native core does not build here: {_UNBUILT}"
)


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


def _engine(robot, *, native_loop: bool, gains=None, learning=None, **kw) -> PerStepEngine:
    plant = ImpedancePlant(robot, gains or robot.gains["low"])
    engine = PerStepEngine(plant, learning or learning_gains(robot), native=native_loop, **kw)
    assert engine.runs_native == native_loop
    return engine


def _learning_runs(robot, plans, learn, w0, executions: int, **kw):
    """``executions`` learning executions of ``plans`` on both loops, from weights ``w0``
    (one per plan): per loop, the records and weights of every execution."""
    out = {}
    for native_loop in (True, False):
        with _engine(robot, native_loop=native_loop, **kw) as engine:
            regressions = [RecursiveRegression(w.copy(), P0=1.0, lam=0.995) for w in w0]
            runs = []
            for _ in range(executions):
                records = engine.run(plans, regressions, learn)
                runs.append((records, [r.w.copy() for r in regressions]))
        out[native_loop] = runs
    return out[True], out[False]


def _assert_agree(native_runs, numpy_runs, tol: float = TOL) -> float:
    """Every execution's records and weights within ``tol``; returns the largest W gap."""
    worst = 0.0
    for (rec_c, w_c), (rec_n, w_n) in zip(native_runs, numpy_runs, strict=True):
        for a, b, wa, wb in zip(rec_c, rec_n, w_c, w_n, strict=True):
            np.testing.assert_array_equal(np.isnan(a.p_m), np.isnan(b.p_m))  # same failures
            ok = ~np.isnan(b.p_m)
            assert np.abs(a.p_m[ok] - b.p_m[ok]).max(initial=0.0) <= tol  # m
            assert np.abs(a.qpos - b.qpos).max() <= tol  # rad
            assert np.abs(a.tau_total_nm - b.tau_total_nm).max() <= 1e3 * tol  # N m
            assert np.abs(a.w_end - b.w_end).max() <= tol
            np.testing.assert_array_equal(a.contact_force_n > 0.0, b.contact_force_n > 0.0)
            worst = max(worst, float(np.abs(wa - wb).max()))
    assert worst <= tol, worst
    return worst


def _zeros(robot, plans):
    return [np.zeros((robot.dof, p.n_basis)) for p in plans]


def test_a_batch_of_reaches_from_several_start_postures_agrees(coman) -> None:
    """Four reaches, two from start postures off home, one a fixed TP (a check run beside
    learning movements): three learning executions."""
    start = coman.home_ee_position_m()
    dmps = [reach_dmp(coman, offset) for offset in reach_offsets_m(8)[:2]] + [
        Dmp.fit(*min_jerk_demo(start + d, start + d + [0.0, 0.1, 0.0], 1.0))
        for d in (np.array([0.0, 0.0, 0.08]), np.array([0.03, 0.0, 0.0]))
    ]
    plans = plans_for(coman, dmps, from_start=True)
    away = [not np.allclose(p.start_qpos(coman), coman.home_qpos, atol=1e-3) for p in plans]
    assert away == [False, False, True, True]
    w0 = [
        np.random.default_rng(i).normal(0.0, 0.3, (coman.dof, p.n_basis))
        for i, p in enumerate(plans)
    ]
    runs = _learning_runs(coman, plans, [True, True, False, True], w0, 3)
    _assert_agree(*runs)
    assert np.array_equal(runs[0][-1][0][2].w_end, w0[2])  # the fixed TP stayed fixed
    assert np.abs(runs[0][-1][1][0] - w0[0]).max() > 0.1  # and the others did learn


def test_the_acceleration_term_and_posture_spring_agree(coman) -> None:
    """K_i != 0 (e_ddot from the previous step's p_dot) and K_q != 0 (the null-space
    spring toward the start posture), which no preset of coman_arm has."""
    gains = replace(coman.gains["low"], ki=2.0, kq_nm_per_rad=5.0)
    plans = plans_for(coman, [reach_dmp(coman, o) for o in reach_offsets_m(8)[[1, 5]]])
    _assert_agree(*_learning_runs(coman, plans, [True, True], _zeros(coman, plans), 3, gains=gains))


def test_the_gain_floor_agrees(coman) -> None:
    """The opt-in floor of one execution's eq. 10 gain (docs/decisions/execution-gain-floor.md)
    is in the step gains both loops are given; from P_0 it acts from the second execution."""
    plans = plans_for(coman, [reach_dmp(coman, o) for o in reach_offsets_m(8)[[1, 5]]])
    floored = _learning_runs(coman, plans, [True, True], _zeros(coman, plans), 3, gain_floor=True)
    _assert_agree(*floored)
    plain = _learning_runs(coman, plans, [True, True], _zeros(coman, plans), 3)
    lifted = np.abs(floored[1][-1][1][0] - plain[1][-1][1][0]).max()
    assert lifted > 0.01  # N m: the floor acted (measured 0.20; the loops 6e-14 apart)


@pytest.mark.parametrize("anti_windup", [True, False])
def test_saturated_motors_agree_with_and_without_anti_windup(coman, anti_windup) -> None:
    """Stiff gains and large learning gains drive the motors into their limits: the windup
    mask and the clip of W to the motor limits (or eq. 10 as written) on both loops."""
    plans = plans_for(coman, [reach_dmp(coman, o) for o in reach_offsets_m(8)[[0, 4]]])
    # tau_f = W psi_n and the normalized bases sum to 1: rows at 1.2 tau_max saturate.
    w0 = [
        sign * np.outer(1.2 * coman.torque_limit_nm, np.ones(p.n_basis))
        for p, sign in zip(plans, (1.0, -1.0), strict=True)
    ]
    runs = _learning_runs(
        coman,
        plans,
        [True, True],
        w0,
        3,
        gains=coman.gains["stiff"],
        learning=LearningGains(alpha_t=400.0, beta_t=40.0),
        anti_windup=anti_windup,
    )
    _assert_agree(*runs)
    saturated = np.abs(runs[1][0][0][0].tau_total_nm) >= coman.torque_limit_nm - 1e-12
    assert saturated.any()  # the case is the one it is named for
    if anti_windup:
        limit = coman.torque_limit_nm[:, None]
        assert all(np.all(np.abs(w) <= limit) for w in runs[0][-1][1])


def test_a_diverging_simulation_fails_on_both_loops(coman, tmp_path, monkeypatch) -> None:
    """Negative joint damping makes the model unstable: MuJoCo's bad-state warnings mark
    both executions failed (NaN positions) on both loops, although a later reset of the
    simulation zeroes the warning counters of one of them (why each step is checked)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT here
    plans = plans_for(coman, [reach_dmp(coman, o) for o in reach_offsets_m(8)[[0, 3]]])
    out = {}
    for native_loop in (True, False):
        plant = ImpedancePlant(coman, coman.gains["low"])
        plant.model.dof_damping[:] = -10.0  # N m s/rad: energy is pumped in
        with PerStepEngine(plant, learning_gains(coman), native=native_loop) as engine:
            regressions = [RecursiveRegression(w) for w in _zeros(coman, plans)]
            records = engine.run(plans, regressions, [True, False])
        out[native_loop] = [bool(np.isnan(r.p_m).all()) for r in records]
    assert out[True] == out[False] == [True, True]


@pytest.mark.parametrize("learn_in_contact", [True, False])
def test_a_strike_on_the_table_agrees_in_contact(learn_in_contact) -> None:
    """coman_arm_hammer: contact forces read from MuJoCo's contacts at every step, and the
    opt-in that stops eq. 10 at the first contact."""
    scene = load_robot("coman_arm_hammer")
    plan = ExecutionPlan(strike_dmp(scene), scene.timestep_s)
    runs = _learning_runs(
        scene, [plan], [True], _zeros(scene, [plan]), 2, learn_in_contact=learn_in_contact
    )
    _assert_agree(*runs)
    (record,), _ = runs[0][0]
    assert (record.contact_force_n > 0.0).any()
    forces = [np.stack([r[0][0].contact_force_n for r in side]) for side in runs]
    assert np.abs(forces[0] - forces[1]).max() <= 1e-6  # N


def test_iiwa14_learns_the_same_on_both_loops() -> None:
    """7 joints, the posture spring (K_q = 50 N m/rad) and its null space; three reaches."""
    robot = iiwa_or_skip()
    plans = plans_for(robot, [reach_dmp(robot, o) for o in reach_offsets_m(8)[[0, 2, 6]]])
    _assert_agree(*_learning_runs(robot, plans, [True, True, True], _zeros(robot, plans), 3))


def test_two_threads_give_the_same_numbers(coman) -> None:
    plans = plans_for(coman, [reach_dmp(coman, o) for o in reach_offsets_m(8)[:3]])
    weights = []
    for nthread in (1, 2):
        with _engine(coman, native_loop=True, nthread=nthread) as engine:
            regressions = [RecursiveRegression(w) for w in _zeros(coman, plans)]
            records = engine.run(plans, regressions, [True] * 3)
        weights.append((np.stack([r.w for r in regressions]), np.stack([r.p_m for r in records])))
    assert np.array_equal(weights[0][0], weights[1][0])
    assert np.array_equal(weights[0][1], weights[1][1])


def test_where_the_numpy_loop_runs(coman, monkeypatch) -> None:
    monkeypatch.setenv("CMPDB_NATIVE", "1")
    plant = ImpedancePlant(coman, coman.gains["low"])
    gains = learning_gains(coman)
    assert PerStepEngine(plant, gains).runs_native  # the default where it builds
    assert not PerStepEngine(plant, gains, backend="reference").runs_native
    assert not PerStepEngine(plant, gains, step_log=StepLog()).runs_native
    with pytest.raises(InvalidInputError, match="native"):
        PerStepEngine(plant, gains, backend="reference", native=True)
    monkeypatch.setenv("CMPDB_NATIVE", "0")
    assert not PerStepEngine(plant, gains).runs_native


def test_the_core_is_built_once_per_source_and_a_failed_build_warns_once(
    tmp_path, monkeypatch, caplog
) -> None:
    monkeypatch.setenv("CMPDB_NATIVE", "1")
    monkeypatch.setenv("CMPDB_NATIVE_CACHE", str(tmp_path))
    built = native.build()
    assert built.parent == tmp_path and built.name.startswith("cmp_loop-")
    stamp = built.stat().st_mtime_ns
    assert native.build() == built and built.stat().st_mtime_ns == stamp  # cached
    assert [p.name for p in tmp_path.iterdir()] == [built.name]  # no temporary left
    monkeypatch.setattr(native, "_state", {})
    monkeypatch.setenv("CMPDB_NATIVE_CACHE", str(tmp_path / "elsewhere"))
    monkeypatch.setenv("CXX", "false")  # a compiler that always fails
    with caplog.at_level("WARNING", logger="server.learning.native"):
        assert native.core() is None
        assert native.core() is None
    # Only this module's records: a service another test left running may log meanwhile.
    ours = [r for r in caplog.records if r.name == "server.learning.native"]
    assert len(ours) == 1 and "runs numpy" in ours[0].getMessage()
    assert not PerStepEngine(
        ImpedancePlant(load_robot("coman_arm"), load_robot("coman_arm").gains["low"]),
        learning_gains(load_robot("coman_arm")),
    ).runs_native
