"""The table "paper vs this run" from an AllReport, and :func:`compare`, which adds the
deviations (server/reports/deviations.py).

The paper's column quotes Petrič et al., Sec. IV and Fig. 2-6. Where the paper gives no
number it says so: its per-target iterations are printed in Fig. 2 and Fig. 4 (images, not
in the text), and it reports no force, error or time figure. Every other cell is measured.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from server.reports.deviations import (
    PAPER_RATIO,
    PAPER_SIDE_ITERATIONS,
    SIDE_TARGET,
    checks,
    fixed_deviations,
    measured_deviations,
)
from server.reports.model import AllReport, RobotRun


@dataclass(frozen=True)
class Row:
    label: str
    paper: str
    measured: tuple[str, ...]  # one per robot, in AllReport.robots order


@dataclass(frozen=True)
class Comparison:
    robots: tuple[str, ...]
    rows: tuple[Row, ...]
    deviations: tuple[str, ...]
    checks: tuple[str, ...] = ()


Cell = Callable[[dict[str, Any], RobotRun], str]


def _mm(x: float) -> str:
    return f"{x * 1e3:.2f}"


def _span_mm(values: list[float]) -> str:
    return f"{_mm(min(values))}-{_mm(max(values))} mm" if values else "-"


def _estimate_first_errors(warm: dict[str, Any]) -> list[float]:
    """The fixed execution of each GPR estimate; the first query, with no database, is
    learned from zero and left out."""
    pairs = zip(warm["provenance"], warm["mean_error_m"], strict=True)
    return [trace[0] for provenance, trace in pairs if provenance != "zero"]


def _ints(values: list[int]) -> str:
    return ", ".join(str(v) for v in values)


def _ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b else "inf"


def _cell(run: RobotRun, name: str, cell: Cell) -> str:
    experiment = run.get(name)
    if experiment is None:
        return "not run"
    if experiment.error is not None:
        return f"failed: {experiment.error}"
    try:
        return cell(experiment.data, run)
    except (KeyError, IndexError, TypeError, ZeroDivisionError) as exc:
        return f"n/a ({type(exc).__name__}: {exc})"  # a protocol's figures changed shape


def _time(name: str) -> Cell:
    def cell(_: dict[str, Any], run: RobotRun) -> str:
        e = run.get(name)
        assert e is not None
        n = e.learning_executions
        motion = f"{n} execution{'s' * (n != 1)} = {e.robot_time_s:.0f} s of robot motion"
        return f"{motion}; the experiment computed in {e.seconds:.1f} s"

    return cell


def _first(d: dict[str, Any], *keys: str) -> Any:
    """The value of the first key present (the hammer protocol's keys have been renamed)."""
    for key in keys:
        if key in d:
            return d[key]
    raise KeyError(keys[0])


def _targets(d: dict[str, Any], key: str) -> list[Any]:
    return [t[key] for t in d["targets"]]


def _forces(h: dict[str, Any], cmp: str = "cmp") -> str:
    """Peak, 10 ms peak, impulse and (if measured) strike speed, CMP / stiff."""
    peak, stiff = h[f"peak_force_{cmp}_n"], h["peak_force_stiff_n"]
    smooth, smooth_stiff = h[f"peak_force_10ms_{cmp}_n"], h["peak_force_10ms_stiff_n"]
    text = (
        f"peak {peak:.0f} / {stiff:.0f} N, ratio {_ratio(peak, stiff)}; 10 ms peak "
        f"{smooth:.0f} / {smooth_stiff:.0f} N, ratio {_ratio(smooth, smooth_stiff)}; impulse "
        f"{h[f'impulse_{cmp}_ns']:.1f} / {h['impulse_stiff_ns']:.1f} N s"
    )
    if f"strike_speed_{cmp}_m_s" in h:
        speeds = h[f"strike_speed_{cmp}_m_s"], h["strike_speed_stiff_m_s"]
        text += f"; strike {speeds[0]:.2f} / {speeds[1]:.2f} m/s"
    if not h["stiff_matched"]:  # the bisection stopped at its bound: no like-for-like ratio
        span = "pre_contact" if "pre_contact_mean_error_cmp_m" in h else "free_space"
        errors = h[f"{span}_mean_error_cmp_m"], h[f"{span}_mean_error_stiff_m"]
        text += (
            f" (stiff NOT matched: {_mm(errors[1])} mm at its K_p bound vs the CMP's "
            f"{_mm(errors[0])} mm, so the ratio compares unequal accuracy)"
        )
    return text


def _hammer_forces(d: dict[str, Any], _: RobotRun) -> str:
    h = d["hammer"]
    text = _forces(h)
    return text if h["converged"] else f"{text} (no CMP: learning stopped)"


def _obstacle(d: dict[str, Any], _: RobotRun) -> str:
    o = d["obstacle"]
    text = f"{_forces(o)}; the TP with the stiff gains: peak {o['peak_force_tp_stiff_n']:.0f} N"
    r = o["rigid"]  # the obstacle is a lower arm (a spring); the same box rigid, for contrast
    return text + (
        f" (a {o['body_region_n_per_m'] / 1e3:g} N/mm lower arm; the box rigid: peak "
        f"ratio {_ratio(r['peak_force_cmp_n'], r['peak_force_stiff_n'])}, 10 ms "
        f"{_ratio(r['peak_force_10ms_cmp_n'], r['peak_force_10ms_stiff_n'])})"
    )


def _hammer_iterations(d: dict[str, Any], _: RobotRun) -> str:
    h = d["hammer"]
    errors = h["pre_contact_mean_error_per_execution_m"]
    state = "converged" if h["converged"] else h["stop_reason"]
    return (
        f"I = {h['iterations']} ({state}); pre-contact mean error "
        f"{_mm(errors[0])} -> {_mm(errors[-1])} mm"
    )


def _ablation(key: str) -> Cell:
    def cell(d: dict[str, Any], _: RobotRun) -> str:
        a = d["hammer"][key]  # with a stiff controller matched to it
        return f"I = {a['iterations']}; {_forces(a)}"

    return cell


def _equal_speed(d: dict[str, Any], _: RobotRun) -> str:
    e = d["hammer"]["equal_speed"]
    return (
        f"at {e['strike_speed_m_s']:.2f} m/s, K_p {e['kp_low_n_per_m']:,.0f} vs "
        f"{e['kp_stiff_n_per_m']:,.0f} N/m: peak {e['peak_force_low_n']:.0f} vs "
        f"{e['peak_force_stiff_n']:.0f} N, ratio {e['ratio']:.2f}; 10 ms {e['ratio_10ms']:.2f}; "
        f"impulse {_ratio(e['impulse_low_ns'], e['impulse_stiff_ns'])}"
    )


#: (experiment, label, the paper's figure, how to read ours)
ROWS: tuple[tuple[str, str, str, Cell], ...] = (
    ("reach", "Exp. 1: targets learned to e_c (8 reaches, 14 cm circle)",
     "all 8 (Sec. IV, Fig. 2)",
     lambda d, _: f"{sum(_targets(d, 'converged'))} of {len(d['targets'])}"),
    ("reach", "Exp. 1: iterations I per target (0, 45, ..., 315 deg)",
     "printed per target in Fig. 2 (a figure; no number in the text)",
     lambda d, _: f"{_ints(_targets(d, 'iterations'))} (sum {sum(_targets(d, 'iterations'))})"),
    ("reach", "Exp. 1: I for g = [0.1, -0.1] (target at -45 deg)",
     f"I = {PAPER_SIDE_ITERATIONS} (Fig. 3)",
     lambda d, _: f"I = {d['targets'][SIDE_TARGET]['iterations']}"),
    ("reach", "Exp. 1: mean tracking error before learning (TP = 0)",
     "not given ('not able to track the desired motion', Fig. 1-2)",
     lambda d, _: _span_mm(_targets(d, "initial_mean_error_m"))),
    ("reach", "Exp. 1: mean tracking error after learning",
     "not given ('significantly improve the tracking accuracy', Fig. 2)",
     lambda d, _: _span_mm(_targets(d, "final_mean_error_m"))),
    ("reach", "Exp. 1: stiff K_p for the same accuracy without a TP",
     "not given ('the robot would be stiff', Sec. IV)",
     lambda d, _: f"{d['stiff_kp_for_same_accuracy']:,.0f} N/m = "
     f"{1 / d['kp_ratio']:.0f}x the low {d['low_kp']:,.0f} N/m"),
    ("reach", "Exp. 1: learning time", "not given", _time("reach")),
    ("expand", "Exp. 2: I from zero (cold), per target",
     "not given in the text (Fig. 5: mean and std per iteration)",
     lambda d, _: f"{_ints(d['cold']['iterations'])} (sum {sum(d['cold']['iterations'])})"),
    ("expand", "Exp. 2: I with GPR (warm), per target",
     "printed per target in Fig. 4 (a figure)",
     lambda d, _: f"{_ints(d['warm']['iterations'])} (sum {sum(d['warm']['iterations'])}), "
     f"order {_ints(d['warm']['order'])}"),
    ("expand", "Exp. 2: ratio cold / warm iterations",
     f"about {PAPER_RATIO:.0f} ('almost twice as fast', Fig. 5)",
     lambda d, _: f"{sum(d['cold']['iterations'])} vs {sum(d['warm']['iterations'])}, "
     f"ratio {_ratio(sum(d['cold']['iterations']), sum(d['warm']['iterations']))}"),
    ("expand", "Exp. 2: mean error of the first execution, cold (learning from a zero TP) vs "
     "warm (the GPR estimate, weights fixed)",
     "not given ('the initial TPs estimations are better', Fig. 4)",
     lambda d, _: f"{_span_mm([t[0] for t in d['cold']['mean_error_m']])} vs "
     f"{_span_mm(_estimate_first_errors(d['warm']))}"),
    ("expand", "Exp. 2: interior query (14 cm at 22.5 deg), from all 8",
     "not in the paper",
     lambda d, _: f"I = {d['interior']['iterations']}, "
     f"first mean error {_mm(d['interior']['mean_error_m'])} mm"),
    ("expand", "Exp. 2: learning time", "not given", _time("expand")),
    ("hammer", "Exp. 3: hammering, I to e_c (pre-contact 1 mm mean)",
     "not given ('not able to track ... in the first two iterations', Fig. 6)",
     _hammer_iterations),
    ("hammer", "Exp. 3: impact force CMP / stiff at equal pre-contact error",
     "no number: the CMP's estimated force only (Fig. 6, bottom); lower than stiff "
     "control with similar tracking is expected (Sec. IV)",
     _hammer_forces),
    ("hammer", "Exp. 3 ablation: strike learned without the table, run on it",
     "not in the paper", _ablation("learned_in_air")),
    ("hammer", "Exp. 3 opt-in: learned on the table, eq. 10 stopped at first contact "
     "(learn_in_contact false)", "not in the paper", _ablation("learned_free_space")),
    ("hammer", "Exp. 3 control: one strike speed, low vs matched stiff gains, same state",
     "not in the paper ('the interaction force is mainly a result of inertia', Sec. IV)",
     _equal_speed),
    ("hammer", "Unforeseen obstacle (reach CMP): peak force CMP / stiff",
     "not measured ('significantly smaller ... with similar tracking performance', Sec. IV)",
     _obstacle),
    ("hammer", "Exp. 3: learning time (hammer on the table)", "not given", _time("hammer")),
)  # fmt: skip


def rows(report: AllReport) -> tuple[Row, ...]:
    return tuple(
        Row(label, paper, tuple(_cell(run, name, cell) for run in report.runs))
        for name, label, paper, cell in ROWS
    )


def compare(report: AllReport) -> Comparison:
    deviations = measured_deviations(report) + fixed_deviations(report)
    return Comparison(report.robots, rows(report), tuple(deviations), tuple(checks(report)))
