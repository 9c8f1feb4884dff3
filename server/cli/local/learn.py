"""``cmpdb learn`` without ``--cmp``: the TP of one minimum-jerk reach, learned here.

The command itself, with its options and the choice between here and a service, is
``server.cli.learn``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

if TYPE_CHECKING:
    from server.learning.learner import IterationLog

console = Console()


def learn_reach(
    *,
    robot: str = "coman_arm",
    offset_m: tuple[float, float, float] = (0.14, 0.0, 0.0),
    engine: str = "exact",
    duration_s: float = 1.0,
    mean_error_mm: float = 1.0,
    max_iterations: int = 15,
) -> None:
    """Learn the TP of one minimum-jerk reach under low-gain impedance control."""
    # Imported here: `cmpdb --help` must not load MuJoCo.
    from server.learning.demos import reach_dmp
    from server.learning.learner import LearningConfig, learn
    from server.learning.robots import load_robot
    from server.learning.sim.factory import make_engine
    from server.learning.sim.plan import plans_for

    arm = load_robot(robot)
    plans = plans_for(arm, [reach_dmp(arm, np.array(offset_m), duration_s)])
    config = LearningConfig(mean_error_m=mean_error_mm * 1e-3, max_iterations=max_iterations)
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console) as progress:
        task = progress.add_task("learning", total=max_iterations, info="")

        def on_iteration(_: int, iteration: int, log: IterationLog) -> None:
            info = f"it {iteration}: mean {log.mean_error_m * 1e3:.2f} mm, e_p {log.e_p:.3f} m"
            progress.update(task, advance=1, info=info)

        with make_engine(arm, engine) as sim:
            (result,) = learn(sim, plans, config=config, iter_callback=on_iteration)
    console.print(
        f"{result.stop_reason}; learning iterations {result.iterations}, "
        f"executions {result.executions}"
    )
    console.print(
        f"mean error {result.trace[0].mean_error_m * 1e3:.2f} mm -> "
        f"{result.final.mean_error_m * 1e3:.3f} mm (max {result.final.max_error_m * 1e3:.3f} mm)"
    )
    if not result.converged:
        raise typer.Exit(code=1)
