"""Torque primitive (eq. 8-9) and recursive regression (eq. 10-13)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from server.learning import (
    Cmp,
    Dmp,
    InvalidInputError,
    IterationSchedule,
    RbfBasis,
    RecursiveRegression,
    TorquePrimitive,
    rls,
)
from server.learning.basis import PSI_FLOOR
from server.learning.rls import LAMBDA
from server.learning.sim import plan as plan_module
from server.learning.sim.plan import ExecutionPlan
from tests.utils import min_jerk

DT_S = 0.001


def torque_profile(t_s: np.ndarray) -> np.ndarray:
    """A gravity-and-friction-like reference profile for 4 joints [N m]. Shape (n, 4)."""
    return np.stack(
        [2.0 + 0.5 * np.sin(np.pi * t_s), 1.0 - t_s, 0.3 * np.cos(2.0 * t_s), 0.5 + 0.0 * t_s],
        axis=-1,
    )


def test_tp_equals_formula() -> None:
    rng = np.random.default_rng(0)
    tp = TorquePrimitive(w=rng.normal(size=(4, 12)), tau_s=1.5, alpha_s=3.0)
    t = np.linspace(0.0, 1.5, 37)
    s = np.exp(-3.0 * t / 1.5)  # eq. 9
    c = np.exp(-3.0 * np.linspace(0.0, 1.0, 12))
    spacing = np.append(np.diff(c), np.diff(c)[-1])
    psi = np.exp(-(1.0 / spacing**2) * (s[:, None] - c) ** 2)  # eq. 6
    expected = (psi @ tp.w.T) / psi.sum(axis=1, keepdims=True)  # eq. 8
    np.testing.assert_allclose(tp.at_times(t), expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tp(s[5]), expected[5], rtol=1e-12, atol=1e-12)
    assert tp(s).shape == (37, 4)


def test_normalized_basis_never_divides_by_zero() -> None:
    basis = RbfBasis(30, 3.0)
    far = basis.normalized(np.array([-50.0, 50.0]))
    assert np.all(np.isfinite(far))
    np.testing.assert_allclose(far.sum(axis=1), 1.0)


def one_pass(regression: RecursiveRegression, tp: TorquePrimitive, t: np.ndarray) -> None:
    """Feed each sample's residual of the TP being learned against the reference."""
    s = tp.phase(t)
    psi = tp.basis.psi(s)
    target = torque_profile(t)
    for k in range(t.size):
        # Locally weighted form: each basis' residual against its own prediction w_ij.
        regression.update(psi[k], target[k][:, None] - regression.w)


def test_rls_recovers_a_known_torque_profile_in_one_pass() -> None:
    # At 2 kHz each basis sees ~70 samples; at 1 kHz the P = 1 prior on w = 0 still weighs
    # ~1/35 per basis after one pass and the RMS error is 1.04 %.
    t = np.arange(0.0, 1.0, 0.0005)
    tp = TorquePrimitive.zeros(4, 30, tau_s=1.0)
    regression = RecursiveRegression(np.zeros((4, 30)))
    one_pass(regression, tp, t)
    estimate = tp.with_weights(regression.w).at_times(t)
    target = torque_profile(t)
    rms_rel = np.sqrt(np.mean((estimate - target) ** 2) / np.mean(target**2))
    assert rms_rel <= 0.01  # 1 % RMS


def test_rls_with_shared_error_signal_converges_over_iterations() -> None:
    """The learner's case: one signal eps_j (eq. 13) per joint, repeated executions."""
    t = np.arange(0.0, 1.0, DT_S)
    tp = TorquePrimitive.zeros(4, 30, tau_s=1.0)
    psi = tp.basis.psi(tp.phase(t))
    target = torque_profile(t)
    regression = RecursiveRegression(np.zeros((4, 30)))
    errors = []
    for _ in range(8):
        for k in range(t.size):
            prediction = tp.basis.normalized(tp.phase(t[k])) @ regression.w.T
            regression.update(psi[k], target[k] - prediction)
        estimate = tp.with_weights(regression.w).at_times(t)
        errors.append(np.sqrt(np.mean((estimate - target) ** 2) / np.mean(target**2)))
    assert errors[0] < 0.1  # 10 % after the first execution
    assert errors[-1] < 0.02  # 2 % after eight
    assert all(b < a for a, b in itertools.pairwise(errors))


def test_covariance_grows_in_basis_tails_and_freezes_below_the_floor() -> None:
    """Eq. 11 as P <- P / lambda where psi -> 0: in a basis' tail (psi above PSI_FLOOR but
    tiny) its covariance grows, by at most 1/lambda per active sample; below the floor it
    is frozen, so over a long hold it never runs away."""
    basis = RbfBasis(30, 3.0)
    t = np.arange(0.0, 4.0, DT_S)  # a 1 s phase, then a 3 s hold past tau
    psi = basis.psi(np.exp(-3.0 * t / 1.0))
    regression = RecursiveRegression(np.zeros((1, 30)))
    peak = np.ones(30)
    for row in psi:
        regression.update(row, np.zeros(1))
        peak = np.maximum(peak, regression.P[0])
    active_steps = (psi >= PSI_FLOOR).sum(axis=0)
    assert peak.max() > 1.1  # P does grow in the tails (measured: 1.34, the last basis)
    assert np.all(peak <= LAMBDA ** (-active_steps.astype(float)) * (1.0 + 1e-9))
    frozen = RecursiveRegression(np.zeros((1, 30)))
    frozen.update(np.full(30, PSI_FLOOR / 10.0), np.ones(1))
    assert np.array_equal(frozen.P, np.ones((1, 30)))  # below the floor: untouched
    assert np.array_equal(frozen.w, np.zeros((1, 30)))


def test_rls_rejects_bad_state() -> None:
    with pytest.raises(InvalidInputError) as info:
        RecursiveRegression(np.full((2, 3), np.nan))
    assert info.value.field == "w0"
    with pytest.raises(InvalidInputError) as info:
        RecursiveRegression(np.zeros((2, 3)), P0=0.0)
    assert info.value.field == "P0"
    with pytest.raises(InvalidInputError) as info:
        RecursiveRegression(np.zeros((2, 3)), lam=1.5)
    assert info.value.field == "lam"
    regression = RecursiveRegression(np.zeros((2, 3)), lam=0.99)
    with pytest.raises(InvalidInputError) as info:
        regression.shared_iteration_gains(IterationSchedule(np.ones((10, 3))))
    assert info.value.field == "schedule"  # built for another lambda
    uneven = RecursiveRegression(np.zeros((2, 3)), P0=np.array([[1.0] * 3, [0.5] * 3]))
    with pytest.raises(InvalidInputError) as info:
        uneven.shared_iteration_gains(IterationSchedule(np.ones((10, 3))))
    assert info.value.field == "P"


def test_tp_rejects_bad_weights() -> None:
    with pytest.raises(InvalidInputError) as info:
        TorquePrimitive(w=np.array([[1.0, np.inf]]), tau_s=1.0)
    assert info.value.field == "tp.w"
    with pytest.raises(InvalidInputError) as info:
        TorquePrimitive(w=np.zeros(5), tau_s=1.0)
    assert info.value.field == "tp.w"
    with pytest.raises(InvalidInputError) as info:
        TorquePrimitive(w=np.zeros((2, 5)), tau_s=-1.0)
    assert info.value.field == "tp.tau_s"


def test_cmp_round_trip_is_exact_and_checks_shapes() -> None:
    rng = np.random.default_rng(3)
    times = np.linspace(0.0, 1.0, 101)
    dmp = Dmp.fit(times, min_jerk(times, 1.0, [0, 0, 0], [0.1, -0.1, 0.0]), n_basis=15)
    tp = TorquePrimitive(w=rng.normal(size=(4, 15)) / 3.0, tau_s=1.0)
    cmp = Cmp(dmp=dmp, tp=tp, c=np.array([0.1, -0.1]), metadata={"robot": "coman_arm"})
    data = cmp.to_dict()
    again = Cmp.from_dict(data)
    assert again.to_dict() == data
    assert again.tp is not None and np.array_equal(again.tp.w, tp.w)
    untrained = Cmp.from_dict({**data, "tp": None})
    assert untrained.tp is None
    with pytest.raises(InvalidInputError) as info:
        Cmp.from_dict({**data, "c": [[0.1, 0.2]]})
    assert info.value.field == "c"
    with pytest.raises(InvalidInputError) as info:
        Cmp.from_dict({**data, "dmp": {**data["dmp"], "g": [0.0, 0.0]}})
    assert info.value.field == "dmp.g"
    with pytest.raises(InvalidInputError) as info:
        Cmp.from_dict({k: v for k, v in data.items() if k != "dmp"})
    assert info.value.field == "dmp"


def test_shared_gain_path_equals_per_sample_updates() -> None:
    """The engine's form of eq. 10-11 (gains precomputed, one multiply-add per step) against
    ``update`` applied sample by sample, past tau where the late bases underflow."""
    rng = np.random.default_rng(2)
    t = np.arange(0.0, 1.3, DT_S)
    tp = TorquePrimitive.zeros(7, 30, tau_s=1.0)
    psi = tp.basis.psi(tp.phase(t))
    eps = rng.normal(size=(t.size, 7))
    w0 = rng.normal(size=(7, 30))
    per_sample = RecursiveRegression(w0, P0=0.5)
    for k in range(t.size):
        per_sample.update(psi[k], eps[k])
    shared = RecursiveRegression(w0, P0=0.5)
    gains = shared.shared_iteration_gains(IterationSchedule(psi))
    w = w0.copy()
    for k in range(t.size):
        w += eps[k][:, None] * gains[k]
    np.testing.assert_allclose(w, per_sample.w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(shared.P, per_sample.P, rtol=1e-12, atol=0)


def test_the_execution_gain_floor_lifts_only_bases_below_it() -> None:
    """``min_execution_gain``: each basis's gains summed over the iteration reach at least the
    floor, those already above it are untouched, P stays eq. 11's, and ``update`` with the
    same ``scale`` gives the same weights (the replay of a hardware execution)."""
    rng = np.random.default_rng(3)
    t = np.arange(0.0, 1.0, DT_S)
    tp = TorquePrimitive.zeros(4, 30, tau_s=1.0)
    psi = tp.basis.psi(tp.phase(t))
    schedule = IterationSchedule(psi, lam=0.999)
    eps = rng.normal(size=(t.size, 4))
    w0 = rng.normal(size=(4, 30))
    plain = RecursiveRegression(w0, P0=1.0, lam=0.999)
    G_first = plain.shared_iteration_gains(schedule).sum(axis=0)  # from P_0: 3.1-4.1
    G_later = plain.shared_iteration_gains(schedule).sum(axis=0)  # averaged: 0.7-0.9
    assert G_first.min() > 2.0 and G_later.max() < 1.0
    floored = RecursiveRegression(w0, P0=1.0, lam=0.999)
    first = floored.shared_iteration_gains(schedule, min_execution_gain=2.0)
    np.testing.assert_array_equal(first.sum(axis=0) >= G_first, True)
    np.testing.assert_allclose(first.sum(axis=0), G_first, rtol=1e-12)  # above 2: untouched
    P_before = floored.P.copy()
    later = floored.shared_iteration_gains(schedule, min_execution_gain=2.0)
    np.testing.assert_allclose(later.sum(axis=0), 2.0, rtol=1e-12)  # lifted to the floor
    np.testing.assert_allclose(floored.P, plain.P, rtol=1e-12, atol=0)  # eq. 11 unchanged
    # sample by sample with the same factor: the same weights
    per_sample = RecursiveRegression(w0, lam=0.999)
    per_sample.P = P_before
    scale = rls.execution_gain_scale(G_later, 2.0)
    for k in range(t.size):
        per_sample.update(psi[k], eps[k], scale=scale)
    w = w0 + np.einsum("kj,ki->ji", eps, later)
    np.testing.assert_allclose(per_sample.w, w, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(rls.execution_gain_scale(G_later, 0.0), 1.0)  # off


def test_plans_of_one_duration_share_one_schedule_equal_to_a_fresh_one() -> None:
    """eq. 11's covariance path depends on the TP basis and the time grid only: two movements
    of the same duration share it, and it is the schedule built from the plan's own psi."""
    times = np.linspace(0.0, 1.0, 1001)
    plans = [
        ExecutionPlan(
            Dmp.fit(times, min_jerk(times, 1.0, [0.4, 0.0, 0.3], [0.4 + dx, 0.05, 0.3])), 0.001
        )
        for dx in (0.05, 0.1)
    ]
    shared = plans[0].schedule(LAMBDA)
    assert plans[1].schedule(LAMBDA) is shared
    fresh = IterationSchedule(plans[1].psi, LAMBDA)
    for name in ("psi", "gain_psi", "A", "C"):
        assert np.array_equal(getattr(shared, name), getattr(fresh, name))
    assert plans[0].schedule(0.99) is not shared
    longer = ExecutionPlan(
        Dmp.fit(2 * times, min_jerk(2 * times, 2.0, [0.4, 0, 0.3], [0.5, 0, 0.3])), 0.001
    )
    assert longer.schedule(LAMBDA) is not shared
    # a bounded store: one more duration than it keeps pushes the oldest out
    for k in range(plan_module.SCHEDULES_KEPT + 1):
        tau = 0.5 + 0.1 * k
        t = np.linspace(0.0, tau, 101)
        ExecutionPlan(Dmp.fit(t, min_jerk(t, tau, [0.4, 0, 0.3], [0.5, 0, 0.3])), 0.01).schedule(
            LAMBDA
        )
    assert len(plan_module._schedules) == plan_module.SCHEDULES_KEPT
