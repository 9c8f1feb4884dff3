"""Can the paper's own settings make small upward reaches converge? The learning matrix with
issue 25's three 1 s upward reaches (2, 5, 10 cm) over a grid of lambda (eq. 11) and r
(alpha_t = r K_p, eq. 13), on eq. 10-11 as written (no opt-in gain floor).

Per (r, lambda): how many of the rows converge, the executions of all rows, the most of any
matrix row, those of the three upward reaches, and the rows that did not converge. Not a
``make bench`` suite (it prints, it keeps no figure): ``python -m bench.rate_sweep coman_arm
0.999,0.998,0.997 0.6,0.7,0.8``. The defaults are lambda 0.999 and the robot's own r
(docs/decisions/learning-rate.md, docs/decisions/execution-gain-floor.md).

``--long-run N`` learns on past convergence instead (e_c 1 um, N executions, every
execution learning; what rejected the paper's 0.995 as the default,
docs/decisions/lambda-per-step.md): per (r, lambda), the rows that stopped as diverged, the
largest ratio of a row's last e_p to its best, and the median and largest last mean error.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from unittest import mock

import numpy as np

from server.experiments.matrix import MatrixRow, Movement, movements, run_matrix
from server.learning import params
from server.learning.learner import LearningConfig
from server.learning.robots import load_robot

UPWARD = tuple(Movement(f"1 s up {cm} cm", (0.0, 0.0, cm / 100)) for cm in (2, 5, 10))


def _grid(
    robot_name: str,
    lambdas: list[float],
    rates: list[float],
    config_of: Callable[[float], LearningConfig],
) -> Iterator[tuple[float, float, list[MatrixRow]]]:
    """(r, lambda, the matrix's rows and the upward reaches learned under them), over the grid."""
    robot = load_robot(robot_name)
    for rate in rates:
        table = {**params.LEARNING_RATE["default"], robot_name: rate}
        with mock.patch.dict(params.LEARNING_RATE, {"default": table}):
            for lam in lambdas:
                yield rate, lam, run_matrix(robot, [*movements(), *UPWARD], config=config_of(lam))


def sweep(robot_name: str, lambdas: list[float], rates: list[float]) -> list[str]:
    lines = []
    for rate, lam, rows in _grid(robot_name, lambdas, rates, lambda lam: LearningConfig(lam=lam)):
        executions = [row.result.executions for row in rows]
        missed = [
            f"{row.movement.name} ({row.result.final.mean_error_m * 1e3:.2f} mm)"
            for row in rows
            if not row.result.converged
        ]
        lines.append(
            f"{robot_name} r {rate} lambda {lam}: {len(rows) - len(missed)}/{len(rows)} "
            f"converged, {sum(executions)} executions, matrix max "
            f"{max(executions[: -len(UPWARD)])}, up 2/5/10 cm {executions[-len(UPWARD) :]}"
            f"; not converged: {', '.join(missed) or 'none'}"
        )
        print(lines[-1], flush=True)
    return lines


def long_run(robot_name: str, lambdas: list[float], rates: list[float], n: int) -> list[str]:
    lines = []

    def config_of(lam: float) -> LearningConfig:
        return LearningConfig(mean_error_m=1e-6, max_iterations=n, lam=lam)

    for rate, lam, rows in _grid(robot_name, lambdas, rates, config_of):
        diverged = [r.movement.name for r in rows if "diverg" in r.result.stop_reason]
        growth = max(r.result.final.e_p / min(log.e_p for log in r.result.trace) for r in rows)
        last_mm = np.array([r.result.final.mean_error_m * 1e3 for r in rows])
        lines.append(
            f"{robot_name} r {rate} lambda {lam}, {n} executions: diverged "
            f"{', '.join(diverged) or 'none'}; last / best e_p at most {growth:.2f}; "
            f"last mean error median {np.median(last_mm):.3f} mm, max {last_mm.max():.3f} mm"
        )
        print(lines[-1], flush=True)
    return lines


def main(argv: list[str]) -> int:
    runs = None
    if len(argv) == 5 and argv[3] == "--long-run":
        runs, argv = int(argv[4]), argv[:3]
    if len(argv) != 3:
        print(__doc__, file=sys.stderr)
        return 2
    lambdas = [float(v) for v in argv[1].split(",")]
    rates = [float(v) for v in argv[2].split(",")]
    if runs is None:
        sweep(argv[0], lambdas, rates)
    else:
        long_run(argv[0], lambdas, rates, runs)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
