"""The unforeseen collision of experiment 3, run with the ``hammer`` protocol.

Unforeseen collision: a reach CMP (target 0, +x 14 cm) learned on the bare arm in free space,
then executed in ``<arm>_obstacle``; the stiff preset without a TP matched to the CMP's
free-space mean error (whole motion: there is no contact in free space); and the CMP's TP
with those stiff gains, which separates the gains' share from the TP's. The obstacle is a
person's lower arm, ISO/TS 15066's 40 N/mm spring (``server.learning.robots.body_region``):
there the transient is v sqrt(k m_eff), resolved at 1 ms, and the clamped phase is what the
controller pushes, so the comparison is about the gains. The same box rigid (``rigid`` in the
JSON) is reported too: its first-step peak is the solver's, inertial, about equal for both.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from server.experiments.scored import (
    Outcome,
    ScoredEngine,
    ScoredRecord,
    execute_once,
    match_stiff_to_error,
    matched,
    scaled_stiff,
)
from server.learning.demos import reach_dmp
from server.learning.learner import LearningConfig, learn
from server.learning.params import ENGINES, learning_params
from server.learning.robots import ImpedanceGains, Robot, load_robot
from server.learning.robots.body_region import LOWER_ARM_N_PER_M
from server.learning.robots.scenes import obstacle_scene
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.tp import TorquePrimitive

OBSTACLE_TARGET_M = np.array([0.14, 0.0, 0.0])


@dataclass(frozen=True)
class ObstacleRuns:
    """The reach CMP, the matched stiff controller without a TP, and the CMP's TP with those
    stiff gains, each run once into the obstacle (a lower arm, ISO/TS 15066's spring) and,
    for the first two, once into the same box made rigid."""

    cmp: Outcome
    stiff: Outcome
    tp_stiff: Outcome
    stiff_factor: float
    body_region_n_per_m: float
    rigid_cmp: Outcome
    rigid_stiff: Outcome

    def to_dict(self) -> dict[str, Any]:
        cmp, stiff, tp = self.cmp, self.stiff, self.tp_stiff
        return {
            "peak_force_cmp_n": cmp.peak_force_n,
            "peak_force_stiff_n": stiff.peak_force_n,
            "ratio": cmp.peak_force_n / stiff.peak_force_n,
            "peak_force_tp_stiff_n": tp.peak_force_n,
            "free_space_mean_error_cmp_m": cmp.mean_error_m,
            "free_space_mean_error_stiff_m": stiff.mean_error_m,
            "impulse_cmp_ns": cmp.impulse_ns,
            "impulse_stiff_ns": stiff.impulse_ns,
            "impulse_tp_stiff_ns": tp.impulse_ns,
            "peak_force_10ms_cmp_n": cmp.smoothed_peak_n,
            "peak_force_10ms_stiff_n": stiff.smoothed_peak_n,
            "peak_force_10ms_tp_stiff_n": tp.smoothed_peak_n,
            "ratio_10ms": cmp.smoothed_peak_n / stiff.smoothed_peak_n,
            "gains_stiff": {
                "kp_n_per_m": stiff.gains.kp_n_per_m,
                "kd_ns_per_m": stiff.gains.kd_ns_per_m,
            },
            "stiff_factor": self.stiff_factor,
            "stiff_matched": matched(cmp, stiff),
            "body_region_n_per_m": self.body_region_n_per_m,
            "rigid": {
                "peak_force_cmp_n": self.rigid_cmp.peak_force_n,
                "peak_force_stiff_n": self.rigid_stiff.peak_force_n,
                "ratio": self.rigid_cmp.peak_force_n / self.rigid_stiff.peak_force_n,
                "peak_force_10ms_cmp_n": self.rigid_cmp.smoothed_peak_n,
                "peak_force_10ms_stiff_n": self.rigid_stiff.smoothed_peak_n,
                "ratio_10ms": self.rigid_cmp.smoothed_peak_n / self.rigid_stiff.smoothed_peak_n,
                "impulse_cmp_ns": self.rigid_cmp.impulse_ns,
                "impulse_stiff_ns": self.rigid_stiff.impulse_ns,
            },
        }


def run_obstacle(
    arm: Robot, *, engine: str = "exact", config: LearningConfig | None = None
) -> ObstacleRuns:
    """Learn the reach on ``arm`` in free space, match stiff to its error, run both into the
    obstacle of ``<arm>_obstacle`` (and of its rigid twin)."""
    scene = load_robot(f"{arm.name}_obstacle")
    rigid = obstacle_scene(arm, body_region_n_per_m=None)
    backend = ENGINES[engine]
    learning = learning_params(arm, engine=engine).gains
    low = arm.gains["low"]
    plan = ExecutionPlan(reach_dmp(arm, OBSTACLE_TARGET_M), arm.timestep_s)
    L = plan.n_steps
    base = LearningConfig()
    config = LearningConfig(
        max_iterations=(config or base).max_iterations, lam=base.lam, p0=base.p0
    )
    with ScoredEngine(ImpedancePlant(arm, low), learning, scored_steps=L, backend=backend) as sim:
        (result,) = learn(sim, [plan], config=config)
    free = result.final.mean_error_m
    factor, _ = match_stiff_to_error(arm, plan, free, learning, scored_steps=L)
    stiff_gains = scaled_stiff(arm, factor)
    zero = plan.zero_tp(arm.dof)

    def into(obstacle: Robot, gains: ImpedanceGains, tp: TorquePrimitive) -> Outcome:
        def run(robot: Robot) -> ScoredRecord:
            return execute_once(robot, gains, plan, tp, learning, scored_steps=L, backend=backend)

        in_scene, in_free = run(obstacle), run(arm)
        return Outcome(
            gains,
            in_free.mean_error_m,
            in_scene.peak_contact_force_n,
            in_scene.contact_impulse_ns,
            in_scene,
        )

    return ObstacleRuns(
        cmp=into(scene, low, result.tp),
        stiff=into(scene, stiff_gains, zero),
        tp_stiff=into(scene, stiff_gains, result.tp),
        stiff_factor=factor,
        body_region_n_per_m=LOWER_ARM_N_PER_M,
        rigid_cmp=into(rigid, low, result.tp),
        rigid_stiff=into(rigid, stiff_gains, zero),
    )
