"""Figures like the paper's Fig. 4 (expansion order and paths) and Fig. 5 (learning rate)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from server.experiments.expand import ExpandReport

ROMAN = ("I", "II", "III", "IV", "V", "VI", "VII", "VIII", "IX", "X")


def write_expand(report: ExpandReport, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path = out_dir / "expand.json"
    json_path.write_text(json.dumps(report.to_dict(), indent=2) + "\n")
    return [
        json_path,
        _paths(report, out_dir / "expand.png"),
        _learning_rate(report, out_dir / "learning_rate.png"),
    ]


def _paths(report: ExpandReport, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 7))
    for position, (target, step) in enumerate(zip(report.order, report.warm, strict=True)):
        desired = report.plans[target].p_d_m
        trace = step.result.trace
        ax.plot(desired[:, 0], desired[:, 1], "r:", lw=1.5)
        for log in trace[1:-1]:
            ax.plot(log.path_m[:, 0], log.path_m[:, 1], color="0.6", lw=0.6)
        ax.plot(trace[0].path_m[:, 0], trace[0].path_m[:, 1], "b-", lw=1.0)
        ax.plot(trace[-1].path_m[:, 0], trace[-1].path_m[:, 1], "k-", lw=2.2)
        label = f"{ROMAN[position]}: I={step.result.iterations}"
        end = (float(desired[-1, 0]), float(desired[-1, 1]))
        ax.annotate(label, end, textcoords="offset points", xytext=(6, 6))
    ax.set_xlabel("x [m] (base frame)")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal")
    ax.set_title(f"{report.robot}: database expansion with GPR (order I..VIII)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _curve(traces: list[list[float]], length: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean and std per iteration; a converged trace holds its last value."""
    padded = np.array([t + [t[-1]] * (length - len(t)) for t in traces]) * 1e3
    return padded.mean(axis=0), padded.std(axis=0)


def _learning_rate(report: ExpandReport, path: Path) -> Path:
    cold = [[log.mean_error_m for log in r.trace] for r in report.cold]
    warm = [[log.mean_error_m for log in s.result.trace] for s in report.warm]
    length = max(len(t) for t in cold + warm)
    fig, ax = plt.subplots(figsize=(7, 4))
    x = np.arange(length)
    for traces, label, color in (
        (cold, "without generalization", "tab:red"),
        (warm, "with GPR generalization", "tab:blue"),
    ):
        mean, std = _curve(traces, length)
        ax.plot(x, mean, "-o", color=color, label=label)
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2)
    ax.axhline(report.e_c_mean_m * 1e3, color="k", ls="--", lw=1, label="e_c (mean)")
    ax.set_xlabel("iteration")
    ax.set_ylabel("mean tracking error [mm]")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(f"{report.robot}: learning rate, mean +- std over 8 targets")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
