"""Figures like the paper's Fig. 2 (paths) and Fig. 3 (TP evolution) from a reach report."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from server.experiments.reach import ReachReport


def write_reach(report: ReachReport, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "reach.json"
    json_path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return [
        json_path,
        _paths_figure(report, out_dir / "reach.png"),
        _torques_figure(report, out_dir / "torques.png"),
    ]


def _paths_figure(report: ReachReport, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 7))
    for plan, result in zip(report.plans, report.results, strict=True):
        desired = plan.p_d_m
        ax.plot(desired[:, 0], desired[:, 1], "r:", lw=1.5)
        for log in result.trace[1:-1]:
            ax.plot(log.path_m[:, 0], log.path_m[:, 1], color="0.6", lw=0.6)
        first, last = result.trace[0].path_m, result.final.path_m
        ax.plot(first[:, 0], first[:, 1], "b-", lw=1.0)
        ax.plot(last[:, 0], last[:, 1], "k-", lw=2.2)
        end = (float(desired[-1, 0]), float(desired[-1, 1]))
        ax.annotate(f"I={result.iterations}", end, textcoords="offset points", xytext=(6, 6))
    ax.set_xlabel("x [m] (base frame)")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(f"{report.robot}: desired (red dotted), first (blue), learned (black)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _torques_figure(report: ReachReport, path: Path, target: int = 7) -> Path:
    """TP of each joint per iteration for one target (default: the one at -45 degrees)."""
    target = min(target, len(report.results) - 1)
    plan, result = report.plans[target], report.results[target]
    n_joints = result.tp.n_joints
    fig, axes = plt.subplots(n_joints, 1, figsize=(7, 1.8 * n_joints), sharex=True)
    axes = np.atleast_1d(axes)
    t = plan.times_s
    for j, ax in enumerate(axes):
        for log in result.trace:
            ax.plot(t, log.tp.at_times(t)[:, j], color="tab:blue", lw=0.7)
        ax.plot(t, result.trace[0].tp.at_times(t)[:, j], "r:", lw=1.5)
        ax.plot(t, result.tp.at_times(t)[:, j], "k-", lw=2.0)
        ax.set_ylabel(f"tau_f,{j + 1} [N m]")
    axes[-1].set_xlabel("t [s]")
    offset = report.offsets_m[target]
    axes[0].set_title(f"TP evolution, goal offset ({offset[0]:.3f}, {offset[1]:.3f}) m")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
