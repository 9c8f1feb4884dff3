"""Eq. 14 over the first steps of an execution only, stiff gains matched to an error, and
the contact-force summary of one execution (:class:`Outcome`).

``ScoredEngine`` is the per-step engine whose records score e_p (and the mean, max, final
errors) over the first ``scored_steps`` steps: the part of a strike before the desired path
enters the table. The weights still learn at every step (eq. 10-13 are untouched); only the
stopping rule looks at the window. It also keeps every record it returned (``history``), so
a protocol can plot each iteration's path and contact force.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from server.learning.error_metric import e_p_m
from server.learning.errors import InvalidInputError
from server.learning.learning_signal import LearningGains
from server.learning.rls import RecursiveRegression
from server.learning.robots import ImpedanceGains, Robot
from server.learning.sim.engine import PerStepEngine
from server.learning.sim.plan import ExecutionPlan
from server.learning.sim.plant import ImpedancePlant
from server.learning.sim.record import ExecutionRecord
from server.learning.tp import TorquePrimitive
from server.learning.validation import FloatArray


@dataclass(frozen=True, eq=False)
class ScoredRecord(ExecutionRecord):
    """An execution whose eq. 14 metrics cover steps [0, ``scored_steps``) only."""

    scored_steps: int = 0

    @cached_property
    def scored_error_m(self) -> FloatArray:
        """||e(j)|| over the scored steps. Shape (scored_steps,) [m]."""
        return self.error_norm_m[: self.scored_steps]

    @property
    def e_p(self) -> float:
        return e_p_m(self.scored_error_m)

    @property
    def mean_error_m(self) -> float:
        return float(self.scored_error_m.mean())

    @property
    def max_error_m(self) -> float:
        return float(self.scored_error_m.max())

    @property
    def final_error_m(self) -> float:
        return float(self.scored_error_m[-1])


class ScoredEngine(PerStepEngine):
    """The per-step engine with records scored over the first ``scored_steps`` steps.

    A learner's e_c is ``mean_error_m * L``: pass ``mean_error_m = e * scored_steps / L`` to
    stop at a mean error e over the window (:func:`window_config_mean`).
    """

    def __init__(
        self,
        plant: ImpedancePlant,
        learning: LearningGains,
        *,
        scored_steps: int,
        nthread: int = 1,
        backend: str = "batch",
        learn_in_contact: bool = True,
        anti_windup: bool = True,
        gain_floor: bool = False,
    ) -> None:
        super().__init__(
            plant,
            learning,
            nthread=nthread,
            backend=backend,
            learn_in_contact=learn_in_contact,
            anti_windup=anti_windup,
            gain_floor=gain_floor,
        )
        if scored_steps < 1:
            raise InvalidInputError("scored_steps", f"must be >= 1, got {scored_steps}")
        self.scored_steps = int(scored_steps)
        self.history: list[list[ScoredRecord]] = []

    def __enter__(self) -> ScoredEngine:
        return self

    def run(
        self,
        plans: Sequence[ExecutionPlan],
        regressions: Sequence[RecursiveRegression],
        learn: Sequence[bool],
    ) -> list[ExecutionRecord]:
        records = [
            ScoredRecord(**_fields(r), scored_steps=min(self.scored_steps, r.times_s.size))
            for r in super().run(plans, regressions, learn)
        ]
        self.history.append(records)
        return list(records)


def _fields(record: ExecutionRecord) -> dict[str, FloatArray]:
    return {
        "times_s": record.times_s,
        "p_d_m": record.p_d_m,
        "p_m": record.p_m,
        "qpos": record.qpos,
        "tau_total_nm": record.tau_total_nm,
        "w_end": record.w_end,
        "contact_force_n": record.contact_force_n,
    }


def window_config_mean(mean_error_m: float, scored_steps: int, n_steps: int) -> float:
    """The ``LearningConfig.mean_error_m`` whose e_c is ``mean_error_m`` x the window."""
    return mean_error_m * scored_steps / n_steps


def scaled_stiff(robot: Robot, factor: float) -> ImpedanceGains:
    """The stiff preset with K_p x ``factor`` and K_d x sqrt(``factor``) (damping ratio kept)."""
    stiff = robot.gains["stiff"]
    return replace(
        stiff,
        kp_n_per_m=stiff.kp_n_per_m * factor,
        kd_ns_per_m=stiff.kd_ns_per_m * float(np.sqrt(factor)),
    )


def execute_once(
    robot: Robot,
    gains: ImpedanceGains,
    plan: ExecutionPlan,
    tp: TorquePrimitive,
    learning: LearningGains,
    *,
    scored_steps: int,
    backend: str = "batch",
) -> ScoredRecord:
    """One execution of ``plan`` with ``tp`` fixed under ``gains``."""
    with ScoredEngine(
        ImpedancePlant(robot, gains), learning, scored_steps=scored_steps, backend=backend
    ) as engine:
        (record,) = engine.execute([plan], [tp])
    assert isinstance(record, ScoredRecord)
    return record


#: The coarse scan of log10 of the stiff factor: 2^3 equal intervals (half a decade on
#: [-2, 2]), the points of the first 3 halvings of a bisection over the whole range.
SCAN_HALVINGS = 3


def match_stiff_to_error(
    robot: Robot,
    plan: ExecutionPlan,
    target_mean_error_m: float,
    learning: LearningGains,
    *,
    scored_steps: int,
    log10_range: tuple[float, float] = (-2.0, 2.0),
    bisections: int = 14,
) -> tuple[float, ScoredRecord]:
    """The stiff preset scaled (:func:`scaled_stiff`) so that its zero-TP execution's mean
    error over the window equals ``target_mean_error_m``. Returns (factor, that execution):
    the lowest factor of a coarse scan of log10 f (SCAN_HALVINGS) that meets the target,
    refined by bisection against the scan point below it, to (range) / 2^bisections in log10
    f. Where the lowest meets it, that; where none does, the scan's point of least error.

    why: the error falls as the gains rise only while the 1 ms loop stays well damped. Near
    the top of the range it can rise again, and there it hangs on rounding: iiwa14's hammer at
    K_p x 100 (4.5e6 N/m) tracked at 2.43 mm on the numpy loop and at 0.15 mm on the compiled
    one, which agree to 1e-14 at the factor that matches (2.1). A bisection over the whole
    range that starts from that end reported "not matched" on one loop and matched on the
    other. The scan's points are points of that bisection's grid, so where the error does
    fall monotonically the result is the same.
    """
    zero = plan.zero_tp(robot.dof)

    def run(log_factor: float) -> ScoredRecord:
        gains = scaled_stiff(robot, 10.0**log_factor)
        return execute_once(robot, gains, plan, zero, learning, scored_steps=scored_steps)

    def error(record: ScoredRecord) -> float:
        return record.mean_error_m if record.is_finite() else np.inf

    scan = np.linspace(log10_range[0], log10_range[1], 2**SCAN_HALVINGS + 1)
    scanned: list[tuple[float, ScoredRecord]] = []
    for log_factor in scan:
        record = run(float(log_factor))
        scanned.append((float(log_factor), record))
        if error(record) <= target_mean_error_m:
            break
    else:  # no factor reaches the target error: the closest the scan came
        log_factor, record = min(scanned, key=lambda item: error(item[1]))
        return 10.0**log_factor, record
    if len(scanned) == 1:
        return 10.0 ** scan[0], scanned[0][1]
    lo, hi = scanned[-2][0], scanned[-1][0]
    for _ in range(max(bisections - SCAN_HALVINGS, 0)):  # the scan did the first halvings
        mid = 0.5 * (lo + hi)
        if error(run(mid)) <= target_mean_error_m:
            hi = mid
        else:
            lo = mid
    # The end closer to the target (both bracket it within 10^(range / 2^bisections)).
    r_lo, r_hi = run(lo), run(hi)
    if abs(error(r_lo) - target_mean_error_m) < abs(error(r_hi) - target_mean_error_m):
        return 10.0**lo, r_lo
    return 10.0**hi, r_hi


#: Window of the smoothed peak [steps]: 10 ms, about what a joint-torque-based force estimate
#: or a filtered F/T sensor sees; the raw peak is the 1 ms step's.
SMOOTHED_PEAK_STEPS = 10


def smoothed_peak_n(force_n: FloatArray, steps: int = SMOOTHED_PEAK_STEPS) -> float:
    """Largest mean of ``force_n`` over ``steps`` consecutive steps [N]."""
    if force_n.size < steps:
        return float(force_n.mean()) if force_n.size else 0.0
    return float(np.convolve(force_n, np.ones(steps) / steps, mode="valid").max())


def mean_after_contact_n(force_n: FloatArray, steps: int = SMOOTHED_PEAK_STEPS) -> float:
    """Mean of ``force_n`` over the ``steps`` steps from its first contact on [N] (0: none).

    The issue's measure of the strike: the momentum handed over plus what the controller
    pushes in the first 10 ms, fixed to the impact, not to wherever the force peaks."""
    touched = np.flatnonzero(force_n > 0.0)
    if touched.size == 0:
        return 0.0
    return float(force_n[int(touched[0]) : int(touched[0]) + steps].sum() / steps)


@dataclass(frozen=True)
class Outcome:
    """One fixed-TP execution in a scene: its gains, tracking error and contact force."""

    gains: ImpedanceGains
    mean_error_m: float
    peak_force_n: float
    impulse_ns: float
    record: ScoredRecord = field(repr=False)

    @property
    def smoothed_peak_n(self) -> float:
        """Peak of the 10 ms mean of the contact force [N]."""
        return smoothed_peak_n(self.record.contact_force_n)

    @property
    def mean_after_contact_n(self) -> float:
        """Mean contact force over the 10 ms from the first contact [N]."""
        return mean_after_contact_n(self.record.contact_force_n)

    @classmethod
    def of(cls, gains: ImpedanceGains, record: ScoredRecord) -> Outcome:
        return cls(
            gains,
            record.mean_error_m,
            record.peak_contact_force_n,
            record.contact_impulse_ns,
            record,
        )


#: A stiff run counts as matched when its error is within this share of the CMP's; outside
#: it the bisection stopped at a bound, and a force ratio compares controllers of different
#: accuracy (docs/decisions/stiff-matching.md).
MATCH_TOLERANCE = 0.05


def matched(cmp: Outcome, stiff: Outcome) -> bool:
    """Whether ``stiff`` was tuned to ``cmp``'s error (the comparison's premise)."""
    return abs(stiff.mean_error_m - cmp.mean_error_m) <= MATCH_TOLERANCE * cmp.mean_error_m
