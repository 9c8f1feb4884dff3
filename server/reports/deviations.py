"""The deviations from the paper: what this run measures against the paper's claims, the
modelling choices that differ from it (their values read from the code), and the run's
cross-checks on itself."""

from __future__ import annotations

from typing import Any

from server.reports.model import EXPERIMENTS, AllReport

#: "learning is almost twice as fast if the initial TPs are defined using statistical
#: generalization" (Sec. IV, Fig. 5): the paper's only ratio.
PAPER_RATIO = 2.0
#: Within this factor of PAPER_RATIO a measured ratio counts as "about the paper's".
RATIO_TOLERANCE = 1.25
#: "5 iterations were needed" for g = [0.1, -0.1] without generalization (Fig. 3): our
#: reach target 7 (14 cm at -45 degrees, [0.099, -0.099]).
PAPER_SIDE_ITERATIONS = 5
SIDE_TARGET = 7
#: The issue's goal for the whole run [s].
WALL_GOAL_S = 120.0


def _targets(d: dict[str, Any], key: str) -> list[Any]:
    return [t[key] for t in d["targets"]]


def _ratio_deviation(robot: str, ratio: float) -> str:
    lo, hi = PAPER_RATIO / RATIO_TOLERANCE, PAPER_RATIO * RATIO_TOLERANCE
    if lo <= ratio <= hi:
        verdict = "about the paper's"
    elif ratio < 1.0:
        verdict = "slower with generalization than from zero, not faster"
    elif ratio < lo:
        verdict = "faster with generalization, but less than the paper's"
    else:
        verdict = "faster than the paper's"
    return (
        f"{robot}, Exp. 2: cold / warm iterations {ratio:.2f} against the paper's "
        f"~{PAPER_RATIO:.0f}: {verdict}."
    )


def _reach_deviations(r: str, d: dict[str, Any]) -> list[str]:
    found = []
    missed = [i for i, t in enumerate(d["targets"]) if not t["converged"]]
    if missed:
        found.append(f"{r}, Exp. 1: targets {missed} did not reach e_c (the paper: all 8).")
    side = d["targets"][SIDE_TARGET]["iterations"]
    if side != PAPER_SIDE_ITERATIONS:
        found.append(f"{r}, Exp. 1: I = {side} for g = [0.1, -0.1] (Fig. 3: 5).")
    return found


def _force_deviation(r: str, where: str, h: dict[str, Any]) -> str | None:
    peak = h["peak_force_cmp_n"] / h["peak_force_stiff_n"]
    smooth = h["peak_force_10ms_cmp_n"] / h["peak_force_10ms_stiff_n"]
    impulse = h["impulse_cmp_ns"] / h["impulse_stiff_ns"]
    if peak <= 1.0 / RATIO_TOLERANCE:
        return None
    return (
        f"{r}, {where}: the CMP's peak force is {peak:.2f}x the stiff controller's, not "
        f"clearly lower (10 ms peak {smooth:.2f}x, impulse {impulse:.2f}x)."
    )


def _hammer_deviations(r: str, d: dict[str, Any]) -> list[str]:
    h, found = d["hammer"], []
    if not h["converged"]:
        found.append(
            f"{r}, Exp. 3: hammer learning stopped ({h['stop_reason']}): no CMP, so no "
            "CMP-vs-stiff comparison (its forces are those of the TP it stopped with)."
        )
    else:
        text = _force_deviation(r, "Exp. 3 (hammer)", h)
        air, free = h["learned_in_air"], h["learned_free_space"]  # each with its stiff match
        if text:
            text += (
                f" Learned without the table and run on it, the CMP's peak is "
                f"{air['ratio']:.2f}x; learned on it with eq. 10 stopped at first contact "
                f"(opt-in), {free['ratio']:.2f}x (10 ms peak {free['ratio_10ms']:.2f}x)."
            )
            same = h["equal_speed"]  # one strike speed, one state: only the gains differ
            text += (
                f" At one strike speed ({same['strike_speed_m_s']:.2f} m/s) the low gains' "
                f"first-step peak is {same['ratio']:.2f}x the stiff ones': it is the face's "
                f"momentum, whatever the gains (10 ms peak {same['ratio_10ms']:.2f}x)."
            )
        found.append(text or "")
    found.append(_force_deviation(r, "unforeseen obstacle", d["obstacle"]) or "")
    return [f for f in found if f]


def measured_deviations(report: AllReport) -> list[str]:
    """What this run finds against the paper's claims, per robot."""
    found: list[str] = []
    for run in report.runs:
        r = run.robot
        found += [f"{r}, {e.name}: not measured, {e.error}" for e in run.experiments if e.error]
        reach, expand, hammer = (run.get(n) for n in EXPERIMENTS)
        try:
            if reach and not reach.error:
                found += _reach_deviations(r, reach.data)
            if expand and not expand.error:
                cold = sum(expand.data["cold"]["iterations"])
                warm = sum(expand.data["warm"]["iterations"])
                found.append(_ratio_deviation(r, cold / warm if warm else float("inf")))
            if hammer and not hammer.error:
                found += _hammer_deviations(r, hammer.data)
        except (KeyError, IndexError, TypeError, ZeroDivisionError) as exc:
            found.append(f"{r}: a figure is missing from a protocol's output ({exc!r}).")
    if report.wall_s > WALL_GOAL_S:
        found.append(f"The run took {report.wall_s:.0f} s, over the {WALL_GOAL_S:.0f} s goal.")
    return found


def checks(report: AllReport) -> list[str]:
    """Cross-checks of the run on itself: Exp. 2's cold set is Exp. 1's 8 movements on the
    same engine and gains, learned in a separate engine, so it must come out the same."""
    found = []
    for run in report.runs:
        reach, expand = run.get("reach"), run.get("expand")
        if reach and expand and not (reach.error or expand.error):
            a = [(t["iterations"], t["final_mean_error_m"]) for t in reach.data["targets"]]
            b = list(
                zip(
                    expand.data["cold"]["iterations"],
                    [m[-1] for m in expand.data["cold"]["mean_error_m"]],
                    strict=True,
                )
            )
            verdict = "identical to" if a == b else "NOT the same as"
            found.append(
                f"{run.robot}: Exp. 2's cold learning (iterations and final errors) is {verdict} "
                "Exp. 1's."
            )
    return found


def _const(module: str, name: str) -> Any:
    """A protocol constant if the protocol still defines it (quoted, never required)."""
    import importlib

    return getattr(importlib.import_module(module), name, None)


def fixed_deviations(report: AllReport) -> list[str]:
    """The modelling choices that differ from the paper, with their values from the code."""
    # Imported here, not for a cycle: these load MuJoCo, which the rest of the report never needs.
    from server.learning.demos import REACH_DURATION_S
    from server.learning.learner import LearningConfig
    from server.learning.params import LEARNING_RATE
    from server.learning.robots.body_region import LOWER_ARM_N_PER_M

    config = LearningConfig()
    rates = ", ".join(f"{k} {v}" for k, v in LEARNING_RATE["default"].items())
    order = _const("server.experiments.expand", "WARM_ORDER")
    solref = _const("server.learning.robots.scenes", "SCENE_SOLREF")
    out = [
        "Simulation (MuJoCo), not the real CoMan, no human tutor: demonstrations are "
        f"synthetic minimum-jerk reaches of {REACH_DURATION_S:.0f} s at 1 kHz.",
    ]
    for run in report.runs:
        m = run.model
        if run.robot == "coman_arm":
            out.append(
                f"coman_arm is a CoMan-like {m['dof']:.0f}-joint arm built from published "
                "figures (assumptions in server/learning/robots/models/coman_arm.xml); its "
                f"Coulomb friction ({m['friction_min_nm']:.2f}-{m['friction_max_nm']:.2f} N m "
                "per joint) is assumed, not a published CoMan value: the TP must absorb it."
            )
        else:
            out.append(f"{run.robot} ({m['dof']:.0f} joints) is an arm the paper never used.")
    out += [
        f"e_c is not given in the paper: here a mean error of {config.mean_error_m * 1e3:g} mm "
        "per step (e_c = L x 1 mm); for the hammer it is judged before contact only.",
        f"alpha_t = r K_p (r: {rates}; the paper's alpha_t = 1 is in units it does not give); "
        f"beta_t / alpha_t = 0.5 s and P_0 = 1 as in the paper; lambda = {config.lam} per 1 ms "
        "step (the paper's 0.995 is the `paper` preset).",
        f"Learning ends on an execution with the TP fixed that meets e_c (tried from "
        f"{config.check_below} e_c); the paper stops at the first e_p < e_c. I counts learning "
        "executions only.",
        "A GPR estimate that misses e_c is learned on from P_0 x r, r = (sigma^2 + "
        "sigma_n^2) / (s^2 + sigma_n^2) the share of the prior variance GPR leaves at the "
        "query (1 far from the examples), clamped per basis at the covariance eq. 11 settles "
        "at when the movement is learned for ever; the paper starts every TP from P_0.",
        "Opt-in, off in this run: a job's gain_floor true lifts one execution's eq. 10 gain "
        "per basis (psi P summed over the execution) to at least K_p / alpha_t, so that an "
        "execution still moves the TP by the impedance's torque at the error once eq. 11 has "
        "averaged over past executions; this run, as the paper, uses eq. 10-11 as written.",
        "K_n's sign is explicit, K_q is added (iiwa14 only), J^+ is damped (1e-6 m^2), K_i = 0.",
    ]
    if order is not None:
        out.append(
            f"Exp. 2's learning order is ours ({', '.join(map(str, order))}: opposite sides "
            "first); Fig. 4's Roman numerals are not legible in our copy of the paper."
        )
    contact = f" (contact time constant {solref[0] * 1e3:g} ms)" if solref else ""
    out.append(
        "Exp. 3: a modelled 16 oz hammer and a table in MuJoCo" + contact + "; the 'stiff' "
        "controller is the stiff preset scaled until its pre-contact error equals the CMP's "
        "(the paper names none); the unforeseen obstacle is a scene of ours: a box that is "
        f"a person's lower arm, ISO/TS 15066's {LOWER_ARM_N_PER_M / 1e3:g} N/mm spring (the "
        "same box rigid is reported too)."
    )
    return out
