"""A figure like the paper's Fig. 6 (z per iteration, the table, the contact force) + JSON.

Force panel: the per-step force (solid) and its 10 ms mean (dashed) for each controller."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from server.experiments.hammer import HammerReport, strike_speed_m_s
from server.experiments.scored import SMOOTHED_PEAK_STEPS


def write_hammer(report: HammerReport, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "hammer.json"
    json_path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return [json_path, _figure(report, out_dir / "hammer.png")]


def _figure(report: HammerReport, path: Path) -> Path:
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7))
    t = report.plan.times_s
    records = report.iterations
    for i, record in enumerate(records):
        if i == 0:
            style = {"color": "tab:blue", "lw": 1.2, "label": "first iteration (TP = 0)"}
        elif i == len(records) - 1:
            style = {"color": "k", "lw": 2.0, "label": "learned CMP (TP fixed)"}
        else:
            style = {"color": "tab:blue", "lw": 0.6, "alpha": 0.5}
        top.plot(t, record.p_m[:, 2], **style)
    top.plot(t, report.plan.p_d_m[:, 2], "r:", lw=1.5, label="desired (DMP)")
    top.plot(t, report.stiff.record.p_m[:, 2], color="tab:orange", lw=1.0, label="stiff, no TP")
    top.axhline(report.table_z_m, color="k", ls=":", lw=1.2, label="table")
    top.axvline(report.pre_contact_steps * report.plan.dt_s, color="0.6", lw=0.8)
    top.set_xlabel("t [s]")
    top.set_ylabel("z of the hammer face [m]")
    top.legend(loc="upper left", fontsize=8)
    top.set_title(
        f"{report.robot}: hammering, I = {report.learning.iterations} "
        f"(pre-contact mean error {report.cmp.mean_error_m * 1e3:.2f} mm, both)"
    )
    curves = (
        ("stiff, no TP", report.stiff, {"color": "tab:orange", "lw": 1.0}),
        ("CMP", report.cmp, {"color": "k", "lw": 1.2}),
        ("CMP learned in the air", report.learned_in_air.cmp, {"color": "tab:green", "lw": 1.0}),
        ("its stiff match", report.learned_in_air.stiff, {"color": "tab:red", "lw": 0.8}),
    )
    for name, outcome, style in curves:
        force = outcome.record.contact_force_n
        bottom.plot(
            t,
            force,
            **style,
            label=f"{name}: {strike_speed_m_s(outcome.record):.2f} m/s, peak "
            f"{outcome.peak_force_n:.0f} N (10 ms: {outcome.smoothed_peak_n:.0f} N), "
            f"impulse {outcome.impulse_ns:.1f} N s",
        )
        mean = np.convolve(force, np.ones(SMOOTHED_PEAK_STEPS) / SMOOTHED_PEAK_STEPS, "same")
        bottom.plot(t, mean, color=style["color"], lw=0.8, ls="--")
    bottom.set_yscale("symlog", linthresh=10.0)
    bottom.set_ylim(0.0, 2e4)  # room for the legend above the peaks
    bottom.set_xlabel("t [s]")
    bottom.set_ylabel("contact force [N]")
    bottom.legend(loc="upper right", fontsize=7)
    touched = np.flatnonzero(report.stiff.record.contact_force_n > 0)
    start = float(t[touched[0]]) - 0.05 if touched.size else float(t[0])
    bottom.set_xlim(max(float(t[0]), start), float(t[-1]))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
