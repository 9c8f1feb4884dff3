"""Experiment 3, the `hammer` protocol (Fig. 6), and the unforeseen collision.

Hammering, in ``<arm>_hammer``: the DMP of a demonstrated lift-and-strike of the hammer's
face (lift ``LIFT_M`` in ``LIFT_S``; a min-jerk swing of ``STRIKE_S`` aimed ``BELOW_TABLE_M``
under the table top; hold ``HOLD_S``). The demonstration records where the hammer went: the
face stops at the table top (0.48 m/s there), so the path is clamped to it and no part of it
lies inside the table (the DMP's 30 basis functions round the stop off over ~20 ms and dip
< 1 mm below). The TP is learned from zero on the low gains, table present (as in Fig. 6),
with no model of the hammer. e_c is judged on the pre-contact part: the steps before the
desired path first goes below the table top. The learned CMP (a) is compared with (b) the
stiff preset without a TP, scaled (K_p x f, K_d x sqrt f) until its pre-contact mean error
equals the CMP's (:func:`~server.experiments.scored.match_stiff_to_error`). Both run
with their TP fixed.

Force measures (all from mj_contactForce, |net force on the robot|): the raw peak (one 1 ms
step), the peak of the 10 ms mean, the impulse, and the strike speed (face's z velocity on
the step before the first contact). The raw peak is the solver's: a steel face on wood is
stiffer than a 1 ms step resolves (``server.learning.robots.scenes``), so it follows the
contact time constant. The 10 ms mean is the momentum handed over in the impact plus what
the controller pushes in the next milliseconds, i.e. what the paper's *estimated*
(joint-torque based, low bandwidth) force shows; it hardly moves with the time constant
(docs/decisions/hammer-and-table.md).

Learning with the table, eq. 13 also learns from the contact phase, where the table holds
the arm and hammer up and stops the face while the desired path still moves down (e_dot
points down), so at the same pre-contact error the CMP strikes faster than the stiff
controller. Ablations, each against the stiff preset matched to *its* pre-contact error:
``learned_in_air`` (the same strike learned with the hammer and no table, run on the table:
both strike at about the same speed, the comparison the matched errors are meant to give)
and ``learned_free_space`` (learned on the table with the opt-in ``learn_in_contact`` False:
the CMP strikes at the demonstrated speed).

The control experiment (``equal_speed``, :mod:`~server.experiments.impact`): the low
gains and the matched stiff ones strike at the demonstrated speed from the same state, with
a perfect feedforward; only the 10 ms mean and the impulse show the gains.

iiwa14 diverges at the first impact: its hammer is held 0.25 m out from a 40 N m wrist (A6),
eq. 13's signal during the impact is several times the motor limits, the online TP saturates
the wrist and the weights run away. ``stiff_matched`` says whether a stiff run met the
CMP's error. Every figure, and what it shows: docs/experiments.md.

The unforeseen collision, run with the hammer, is :mod:`server.experiments.obstacle`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.experiments.impact import EqualSpeed, strikes_at_equal_speed
from server.experiments.obstacle import ObstacleRuns, run_obstacle
from server.experiments.scored import (
    Outcome,
    ScoredEngine,
    ScoredRecord,
    execute_once,
    match_stiff_to_error,
    matched,
    scaled_stiff,
    window_config_mean,
)
from server.learning.demos import min_jerk
from server.learning.dmp import Dmp
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.params import ENGINES, learning_params
from server.learning.robots import ImpedanceGains, Robot, load_robot
from server.learning.robots.registry import HANDLE_DIR
from server.learning.robots.scenes import hammer_scene
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.validation import FloatArray

LIFT_M = 0.06
LIFT_S = 0.5
STRIKE_S = 0.35
HOLD_S = 0.15
BELOW_TABLE_M = 0.02
DEMO_RATE_HZ = 1000.0
#: e_c over the pre-contact part, as a mean per step (the reach protocols' 1 mm).
PRE_CONTACT_MEAN_ERROR_M = 1e-3


def table_top_z_m(scene: Robot) -> float:
    """Height of the table's top in the base frame [m]."""
    data = scene.make_data()
    geom = scene.model.geom("table")
    return float(data.geom_xpos[geom.id][2] + scene.model.geom_size[geom.id][2])


def strike_demo(scene: Robot) -> tuple[FloatArray, FloatArray]:
    """(times [s] Shape (n,), face positions [m] Shape (n, 3)): lift, strike, hold.

    The swing is aimed ``BELOW_TABLE_M`` under the top; the face stops on it."""
    p0 = scene.home_ee_position_m()
    up = p0 + np.array([0.0, 0.0, LIFT_M])
    low = np.array([p0[0], p0[1], table_top_z_m(scene) - BELOW_TABLE_M])
    times = np.arange(0.0, LIFT_S + STRIKE_S + HOLD_S + 0.5 / DEMO_RATE_HZ, 1.0 / DEMO_RATE_HZ)
    lift = min_jerk(times, LIFT_S, p0, up)
    strike = min_jerk(times - LIFT_S, STRIKE_S, up, low)
    strike[:, 2] = np.maximum(strike[:, 2], table_top_z_m(scene))  # the face stops on the top
    return times, np.where((times < LIFT_S)[:, None], lift, strike)


def demonstrated_strike_speed_m_s(scene: Robot) -> float:
    """Downward speed of the demonstration on the step before it reaches the top [m/s]."""
    times, positions = strike_demo(scene)
    k = int(np.flatnonzero(positions[:, 2] <= table_top_z_m(scene))[0])
    return float(positions[k - 2, 2] - positions[k - 1, 2]) / float(times[1] - times[0])


def strike_dmp(scene: Robot) -> Dmp:
    """The classic fit (``smoothing="none"``): the demonstration is exact, made here, and its
    strike stops dead on the table top, a kink that the position fit would round off ahead
    of the contact (measured: the peak force ratio of the table-learned CMP 1.64 -> 2.48)."""
    times, positions = strike_demo(scene)
    return Dmp.fit(times, positions, smoothing="none")


def strike_speed_m_s(record: ExecutionRecord) -> float:
    """Downward speed of the face on the step before its first contact [m/s] (0: none)."""
    touched = np.flatnonzero(record.contact_force_n > 0.0)
    if touched.size == 0 or touched[0] < 2:
        return 0.0
    k = int(touched[0])
    dt = float(record.times_s[1] - record.times_s[0])
    return float(record.p_m[k - 2, 2] - record.p_m[k - 1, 2]) / dt


def pre_contact_steps(plan: ExecutionPlan, table_z_m: float) -> int:
    """Steps before the desired face first goes below the table top."""
    below = np.flatnonzero(plan.p_d_m[:, 2] < table_z_m)
    return int(below[0]) if below.size else plan.n_steps


@dataclass(frozen=True)
class HammerReport:
    robot: str
    engine: str
    table_z_m: float
    pre_contact_steps: int
    plan: ExecutionPlan = field(repr=False)
    learning: LearningResult = field(repr=False)
    #: Every learning execution (and the check), full rate: path, contact force.
    iterations: tuple[ScoredRecord, ...] = field(repr=False)
    cmp: Outcome
    stiff: Outcome
    stiff_factor: float
    #: Ablations, each run on the table against the stiff preset matched to *its* error:
    #: the strike learned with the hammer and no table; learned on the table with eq. 10
    #: stopped at each execution's first contact (``learn_in_contact`` False, the opt-in).
    learned_in_air: Ablation
    learned_free_space: Ablation
    #: The control experiment: low and matched stiff gains striking at the demonstrated
    #: speed from the same state (:mod:`~server.experiments.impact`).
    equal_speed: EqualSpeed
    obstacle: ObstacleRuns

    def to_dict(self) -> dict[str, Any]:
        def gains(g: ImpedanceGains) -> dict[str, float]:
            return {"kp_n_per_m": g.kp_n_per_m, "kd_ns_per_m": g.kd_ns_per_m}

        return {
            "robot": self.robot,
            "engine": self.engine,
            "hammer": {
                # the comparison's keys as for the ablations; learning's own on top
                **Ablation(self.cmp, self.stiff, self.learning.iterations).to_dict(),
                "executions": self.learning.executions,
                "converged": self.learning.converged,
                "stop_reason": self.learning.stop_reason,
                "pre_contact_mean_error_per_execution_m": [
                    log.mean_error_m for log in self.learning.trace
                ],
                "gains_cmp": gains(self.cmp.gains),
                "gains_stiff": gains(self.stiff.gains),
                "stiff_factor": self.stiff_factor,
                "table_z_m": self.table_z_m,
                "pre_contact_s": self.pre_contact_steps * self.plan.dt_s,
                "learned_in_air": self.learned_in_air.to_dict(),
                "learned_free_space": self.learned_free_space.to_dict(),
                "equal_speed": self.equal_speed.to_dict(),
            },
            "obstacle": self.obstacle.to_dict(),
        }


@dataclass(frozen=True)
class Ablation:
    """A strike CMP learned another way, run on the table, and the stiff preset matched to
    its pre-contact error there."""

    cmp: Outcome
    stiff: Outcome
    iterations: int

    def to_dict(self) -> dict[str, Any]:
        cmp, stiff = self.cmp, self.stiff
        return {
            "iterations": self.iterations,
            "pre_contact_mean_error_cmp_m": cmp.mean_error_m,
            "pre_contact_mean_error_stiff_m": stiff.mean_error_m,
            "peak_force_cmp_n": cmp.peak_force_n,
            "peak_force_stiff_n": stiff.peak_force_n,
            "ratio": cmp.peak_force_n / stiff.peak_force_n,
            "impulse_cmp_ns": cmp.impulse_ns,
            "impulse_stiff_ns": stiff.impulse_ns,
            "peak_force_10ms_cmp_n": cmp.smoothed_peak_n,
            "peak_force_10ms_stiff_n": stiff.smoothed_peak_n,
            "ratio_10ms": cmp.smoothed_peak_n / stiff.smoothed_peak_n,
            "strike_speed_cmp_m_s": strike_speed_m_s(cmp.record),
            "strike_speed_stiff_m_s": strike_speed_m_s(stiff.record),
            "mean_force_10ms_after_contact_cmp_n": cmp.mean_after_contact_n,
            "mean_force_10ms_after_contact_stiff_n": stiff.mean_after_contact_n,
            "ratio_mean_10ms_after_contact": _ratio(
                cmp.mean_after_contact_n, stiff.mean_after_contact_n
            ),
            "impulse_ratio": _ratio(cmp.impulse_ns, stiff.impulse_ns),
            "kp_stiff_n_per_m": stiff.gains.kp_n_per_m,
            "stiff_matched": matched(cmp, stiff),
        }


def _ratio(a: float, b: float) -> float:
    """a / b; NaN when the stiff run never touched the table (nothing to compare)."""
    return a / b if b > 0.0 else float("nan")


def _window_config(config: LearningConfig, n_pre: int, n_steps: int) -> LearningConfig:
    return LearningConfig(
        mean_error_m=window_config_mean(PRE_CONTACT_MEAN_ERROR_M, n_pre, n_steps),
        max_iterations=config.max_iterations,
        lam=config.lam,
        p0=config.p0,
    )


def run_hammer(
    arm: Robot,
    *,
    engine: str = "exact",
    config: LearningConfig | None = None,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
) -> HammerReport:
    """Both experiments for ``arm`` (a bare arm of the registry: its two scenes are used).

    ``config``: its max_iterations, lambda and P_0 are used; e_c is the pre-contact 1 mm.
    ``cmp`` is the last execution: the check of the stored TP when learning converged
    (``learning.converged``), else the execution it stopped on.
    """
    scene = load_robot(f"{arm.name}_hammer")
    backend = ENGINES[engine]
    learning = learning_params(arm, engine=engine).gains
    low = arm.gains["low"]
    plan = ExecutionPlan(strike_dmp(scene), scene.timestep_s)
    table_z = table_top_z_m(scene)
    n_pre = pre_contact_steps(plan, table_z)
    window = _window_config(config or LearningConfig(), n_pre, plan.n_steps)
    with ScoredEngine(
        ImpedancePlant(scene, low), learning, scored_steps=n_pre, backend=backend
    ) as sim:
        (result,) = learn(sim, [plan], config=window, iter_callback=iter_callback)
        iterations = tuple(records[0] for records in sim.history)
    cmp = Outcome.of(low, iterations[-1])  # the last execution: the check of the stored TP
    factor, stiff_record = match_stiff_to_error(
        scene, plan, cmp.mean_error_m, learning, scored_steps=n_pre
    )
    stiff = Outcome.of(scaled_stiff(scene, factor), stiff_record)

    def ablation(learn_on: Robot, *, learn_in_contact: bool = True) -> Ablation:
        with ScoredEngine(
            ImpedancePlant(learn_on, low),
            learning,
            scored_steps=n_pre,
            backend=backend,
            learn_in_contact=learn_in_contact,
        ) as sim:
            (learned,) = learn(sim, [plan], config=window)
        run = execute_once(
            scene, low, plan, learned.tp, learning, scored_steps=n_pre, backend=backend
        )
        f, stiff_run = match_stiff_to_error(
            scene, plan, run.mean_error_m, learning, scored_steps=n_pre
        )
        return Ablation(
            Outcome.of(low, run), Outcome.of(scaled_stiff(scene, f), stiff_run), learned.iterations
        )

    in_air = ablation(hammer_scene(arm, HANDLE_DIR, table=False))
    free_space = ablation(scene, learn_in_contact=False)
    speed = demonstrated_strike_speed_m_s(scene)
    control = strikes_at_equal_speed(scene, table_z, low, stiff.gains, speed)
    obstacle = run_obstacle(arm, engine=engine, config=config)
    return HammerReport(
        robot=arm.name,
        engine=engine,
        table_z_m=table_z,
        pre_contact_steps=n_pre,
        plan=plan,
        learning=result,
        iterations=iterations,
        cmp=cmp,
        stiff=stiff,
        stiff_factor=factor,
        learned_in_air=in_air,
        learned_free_space=free_space,
        equal_speed=control,
        obstacle=obstacle,
    )
