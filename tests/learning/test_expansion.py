"""Autonomous database expansion (paper §III) and experiment 2, on coman_arm and iiwa14."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor

from server.experiments.beyond import run_active, run_duration_payload
from server.experiments.expand import run_expand
from server.learning.demos import reach_dmp
from server.learning.expansion import expand
from server.learning.gpr.hyper import JITTER, KernelParams, fit_hyperparameters, length_scale_floor
from server.learning.gpr.model import GprModel
from server.learning.gpr.space import GOAL_OFFSET_2D
from server.learning.robots import load_robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import plans_for
from tests.utils import iiwa_or_skip

pytestmark = pytest.mark.slow  # the paper's Exp. 2, learned: not in make test-fast


@pytest.fixture(scope="module")
def coman():
    return load_robot("coman_arm")


def test_expansion_starts_from_zero_then_reuses_what_it_learned(coman) -> None:
    def plan_for(c, _dmp):
        return plans_for(coman, [reach_dmp(coman, np.array([c[0], c[1], 0.0]))])[0]

    added = []
    with make_engine(coman) as engine:
        steps = expand(
            engine,
            GOAL_OFFSET_2D,
            [[0.14, 0.0], [0.14, 0.0]],
            plan_for,
            on_added=lambda i, cmp, step: added.append(i),
        )
    first, again = steps
    assert first.provenance == "zero" and first.result.iterations >= 2
    # The same query again: GPR over one example returns it, which already meets e_c.
    assert again.provenance == "generalized" and again.result.iterations == 0
    assert added == [0, 1]
    assert again.cmp is not None and again.cmp.metadata["provenance"] == "generalized"
    assert again.cmp.tp is not None and np.all(np.isfinite(again.cmp.tp.w))


@pytest.fixture(scope="module")
def expand_report(coman):
    return run_expand(coman)


def test_expand_protocol(expand_report) -> None:
    report = expand_report
    data = report.to_dict()
    assert all(r.converged for r in report.cold)
    assert all(s.result.converged for s in report.warm)
    assert data["warm"]["provenance"][0] == "zero"
    # The interior query between two learned ones passes e_c from the generalized CMP at
    # once (measured 0.82 mm).
    assert data["interior"]["iterations"] == 0
    assert data["interior"]["mean_error_m"] < 1e-3  # e_c: 1 mm
    # Warm starts learn from P_0 x the GPR variance ratio (warm_start.py): 1 with one example
    # or none (nothing known between opposite reaches), down to 0.04-0.07 for the diagonals
    # and 0.028 for the interior query, with 8 around it (measured).
    ratios = data["warm"]["variance_ratio"]
    assert ratios[:3] == [1.0, 1.0, 1.0]
    assert max(ratios[4:]) < 0.1 and data["interior"]["variance_ratio"] < min(ratios[4:])
    # Measured 21 cold vs 20 warm learning iterations (1.05; 0.88 with the former fixed
    # WARM_START_BELOW). The goal of 2 is out of reach of any P_0 here: an oracle choosing
    # the best of six per query reaches 1.31 (bench/warm_oracle.py, docs/decisions/
    # warm-start.md), because the first three warm starts are worse than a zero TP.
    assert data["ratio"] >= 1.0
    # Once 4 examples surround them, the diagonals V-VIII start (TP fixed) far closer than a
    # zero TP does (measured 3.5-6.5 mm, mean 4.8, against 12-33 mm, mean 20).
    with make_engine(load_robot(report.robot)) as engine:
        zero = engine.execute(list(report.plans), [p.zero_tp(4) for p in report.plans])
    diagonal_starts = [s.result.trace[0].mean_error_m for s in report.warm[4:]]
    assert np.mean(diagonal_starts) < 0.4 * np.mean([r.mean_error_m for r in zero])


def test_expand_protocol_on_iiwa14_learns_at_least_twice_as_fast() -> None:
    # The paper's "almost twice as fast" holds on the Menagerie arm: measured 16 cold vs 6
    # warm learning iterations (ratio 2.67; the oracle P_0 of bench/warm_oracle gets the
    # same); the interior query starts at 0.70 mm.
    data = run_expand(iiwa_or_skip()).to_dict()
    assert data["ratio"] >= 2.0
    assert data["interior"]["iterations"] == 0
    assert data["interior"]["mean_error_m"] < 1e-3


def test_coulomb_friction_is_what_limits_generalization_on_coman_arm(coman, expand_report) -> None:
    # Coulomb friction flips sign with each joint's velocity, so the TP it asks for jumps
    # between reach directions and interpolates badly. Measured without it: the diagonals
    # start at 0.8-1.5 mm (mean 1.1) instead of 3.5-4.9 (mean 4.0), and the interior query
    # at 0.70 mm instead of 0.82 mm (0 iterations both; 0.46 mm frictionless with the former
    # WARM_START_BELOW, whose database differed). Iterations: 16 cold vs 12 warm frictionless
    # (ratio 1.33), 21 vs 20 with friction (1.05).
    def frictionless_spec():
        spec = coman.spec_factory()
        for joint in spec.joints:
            joint.frictionloss = 0.0
        return spec

    frictionless = run_expand(dataclasses.replace(coman, spec_factory=frictionless_spec))
    diagonals = slice(4, 8)  # order positions V-VIII, each between two learned neighbours
    starts = {
        name: [step.result.trace[0].mean_error_m for step in report.warm[diagonals]]
        for name, report in (("friction", expand_report), ("frictionless", frictionless))
    }
    assert np.mean(starts["frictionless"]) < 0.5 * np.mean(starts["friction"])
    assert frictionless.interior.result.iterations == 0
    assert (
        frictionless.interior.result.trace[0].mean_error_m
        < expand_report.interior.result.trace[0].mean_error_m
    )


def test_hyperparameter_fit_on_learned_reaches_does_not_depend_on_its_start(
    expand_report,
) -> None:
    """Without the length-scale floor, starts at l >= 3 ended at l = 0.01 ("all noise"): the
    22.5 degree estimate was then the examples' mean (27.9 mm tracking error, not 0.68 mm)."""
    cmps = [step.cmp for step in expand_report.warm if step.cmp is not None]
    # The model's own normalisation, so the fit sees exactly what GprModel.fit gives it.
    model = GprModel.fit(cmps, GOAL_OFFSET_2D)
    x_mean, x_scale = model.input_normalisation
    y_mean, y_scale, varying = model.output_normalisation
    C = np.stack([cmp.c for cmp in cmps])
    Y = np.stack([model.layout.vector(cmp) for cmp in cmps])
    X = (C - x_mean) / x_scale
    Y = (Y[:, varying] - y_mean[varying]) / y_scale[varying]
    floor = length_scale_floor(X)
    assert 0.5 < floor < 0.6  # half of the 45 degree chord, 1.08 in normalised units
    z = (expand_report.interior.query - x_mean) / x_scale
    predictions, length_scales, lml = [], [], []
    for start_l in (0.05, 1.0, 3.0, 5.0, 30.0):
        start = np.log([1.0, start_l, start_l, 1e-4])
        kernel, value = fit_hyperparameters(
            X, Y, n_restarts=0, rng=np.random.default_rng(0), starts=[start]
        )
        gp = GaussianProcessRegressor(kernel=kernel, optimizer=None, alpha=JITTER).fit(X, Y)
        predictions.append(gp.predict(z[None])[0])
        length_scales.append(KernelParams.of(kernel).length_scales)
        lml.append(float(value))
    # Measured: length scales 0.83-1.02 against a floor of 0.54, every start in one or two
    # optima; the best is reached from a majority of the 5 starts (restarts keep it).
    assert np.all(np.stack(length_scales) > 1.5 * floor)  # never the "all noise" l -> 0
    best = int(np.argmax(lml))
    shared = [i for i in range(len(lml)) if lml[best] - lml[i] < 1e-3]
    assert len(shared) >= 3
    spread = np.ptp(np.stack([predictions[i] for i in shared]), axis=0).max()
    assert spread < 1e-3  # normalised units: one optimum; measured ~1e-6


def test_generalizing_over_duration_and_payload_saves_iterations(coman) -> None:
    variants, n_db = run_duration_payload(coman, directions_rad=(0.0,))
    assert n_db == 4
    (variant,) = variants  # 1.0 s with 0.5 kg, between 0.8/1.2 s and 0/1 kg
    assert variant.generalized_iterations < variant.zero_iterations
    # measured: 0.88 mm from the estimate (TP fixed), 0 iterations, against 6.6 mm in the
    # first zero-TP execution (which already learns within itself) and 2 iterations
    assert variant.generalized_first_mean_error_m < 0.25 * variant.zero_first_mean_error_m


def test_active_order_shrinks_uncertainty_faster(coman) -> None:
    comparison = run_active(coman, budget=6)
    active, uniform = comparison.active.max_std, comparison.uniform.max_std
    assert active.mean() < uniform.mean()
    assert active[-1] <= uniform[-1] + 0.05
