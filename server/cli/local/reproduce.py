"""``cmpdb reproduce reach|expand|beyond|hammer|all``: the paper's experiments, figures and
JSON, run by the learning core in this process."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Table

from server.cli.local.errors import friendly
from server.cli.output import print_table
from server.cli.progress import executions

console = Console()

EngineOpt = Annotated[
    str,
    typer.Option(help="exact (mujoco.batch, default) or reference (plain MuJoCo per simulation)."),
]
DatabaseUrlOpt = Annotated[
    str | None,
    typer.Option(help="Database of a registered robot (default: CMPDB_DATABASE_URL)."),
]


@friendly
def reproduce_reach(
    out: Annotated[Path, typer.Option(help="Output folder.")],
    robot: Annotated[str, typer.Option(help="Robot of the registry.")] = "coman_arm",
    engine: EngineOpt = "exact",
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Experiment 1: 8 reaches on a 14 cm circle learned from zero (Fig. 2, Fig. 3)."""
    from server.cli.local.robots import load_any_robot
    from server.experiments.reach import run_reach
    from server.reports.reach import write_reach

    arm = load_any_robot(robot, database_url)
    with executions(console, "reach") as on_iteration:
        report = run_reach(arm, engine=engine, iter_callback=on_iteration)
    paths = write_reach(report, out)
    data = report.to_dict()
    table = Table("offset [m]", "iterations", "first mean [mm]", "final mean [mm]", "converged")
    for target in data["targets"]:
        table.add_row(
            " ".join(f"{v:+.3f}" for v in target["goal_offset_m"][:2]),
            str(target["iterations"]),
            f"{target['initial_mean_error_m'] * 1e3:.2f}",
            f"{target['final_mean_error_m'] * 1e3:.3f}",
            str(target["converged"]),
        )
    print_table(console, table)
    console.print(
        f"K_p low {data['low_kp']:.0f} N/m; stiff K_p for the same accuracy without TP "
        f"{data['stiff_kp_for_same_accuracy']:.0f} N/m (ratio {data['kp_ratio']:.4f})"
    )
    for path in paths:
        console.print(f"wrote {path}")


@friendly
def reproduce_expand(
    out: Annotated[Path, typer.Option(help="Output folder.")],
    robot: Annotated[str, typer.Option(help="Robot of the registry.")] = "coman_arm",
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Experiment 2: the 8 reaches learned from zero vs. with GPR (Fig. 4, Fig. 5)."""
    from server.cli.local.robots import load_any_robot
    from server.experiments.expand import run_expand
    from server.reports.expand import write_expand

    arm = load_any_robot(robot, database_url)
    with executions(console, "expand") as on_iteration:
        report = run_expand(arm, iter_callback=on_iteration)
    data = report.to_dict()
    console.print(
        f"cold iterations {data['cold']['iterations']} (sum {sum(data['cold']['iterations'])})"
    )
    console.print(
        f"warm iterations {data['warm']['iterations']} (sum {sum(data['warm']['iterations'])}), "
        f"order {data['warm']['order']}"
    )
    interior = data["interior"]
    console.print(
        f"ratio {data['ratio']:.2f}; interior query {np.round(interior['query'], 4).tolist()}: "
        f"{interior['iterations']} iterations, first mean error "
        f"{interior['mean_error_m'] * 1e3:.3f} mm"
    )
    for path in write_expand(report, out):
        console.print(f"wrote {path}")


@friendly
def reproduce_beyond(
    out: Annotated[Path, typer.Option(help="Output folder.")],
    robot: Annotated[str, typer.Option(help="Robot of the registry.")] = "coman_arm",
    budget: Annotated[int, typer.Option(help="Queries of the active expansion.")] = 8,
    database_url: DatabaseUrlOpt = None,
) -> None:
    """Beyond the paper: active expansion, and generalization over duration and payload."""
    import json

    from server.cli.local.robots import load_any_robot
    from server.experiments.beyond import beyond_to_dict, run_active, run_duration_payload

    arm = load_any_robot(robot, database_url)
    with executions(console, "active expansion"):  # no callback: spinner and clock
        active = run_active(arm, budget=budget)
    with executions(console, "duration and payload"):
        variants, n_db = run_duration_payload(arm)
    data = beyond_to_dict(active, variants, n_db)
    console.print(f"max std, active : {np.round(active.active.max_std, 3).tolist()}")
    console.print(f"max std, uniform: {np.round(active.uniform.max_std, 3).tolist()}")
    for variant in variants:
        console.print(
            f"variant {np.round(variant.query, 3).tolist()}: {variant.zero_iterations} iterations "
            f"from zero, {variant.generalized_iterations} from the GPR estimate"
        )
    out.mkdir(parents=True, exist_ok=True)
    path = out / "beyond.json"
    path.write_text(json.dumps(data, indent=2) + "\n")
    console.print(f"wrote {path}")


@friendly
def reproduce_hammer(
    out: Annotated[Path, typer.Option(help="Output folder.")],
    robot: Annotated[str, typer.Option(help="An arm; its _hammer and _obstacle scenes run.")] = (
        "coman_arm"
    ),
    engine: EngineOpt = "exact",
) -> None:
    """Experiment 3: hammering (Fig. 6) and an unforeseen collision, CMP vs stiff."""
    from server.experiments.hammer import run_hammer
    from server.learning.robots import load_robot
    from server.reports.hammer import write_hammer

    with executions(console, "hammer") as on_iteration:
        report = run_hammer(load_robot(robot), engine=engine, iter_callback=on_iteration)
    data = report.to_dict()
    hammer, obstacle = data["hammer"], data["obstacle"]
    console.print(
        f"hammer: {hammer['iterations']} learning iterations ({hammer['stop_reason']}); "
        f"pre-contact mean error CMP {hammer['pre_contact_mean_error_cmp_m'] * 1e3:.3f} mm, "
        f"stiff {hammer['pre_contact_mean_error_stiff_m'] * 1e3:.3f} mm "
        f"(K_p {hammer['gains_stiff']['kp_n_per_m']:.0f} N/m)"
    )
    console.print(
        f"hammer: peak force CMP {hammer['peak_force_cmp_n']:.1f} N, stiff "
        f"{hammer['peak_force_stiff_n']:.1f} N, ratio {hammer['ratio']:.2f}; impulse CMP "
        f"{hammer['impulse_cmp_ns']:.2f} N s, stiff {hammer['impulse_stiff_ns']:.2f} N s"
    )
    console.print(
        f"obstacle: peak force CMP {obstacle['peak_force_cmp_n']:.1f} N, stiff "
        f"{obstacle['peak_force_stiff_n']:.1f} N, ratio {obstacle['ratio']:.2f}; TP with stiff "
        f"gains {obstacle['peak_force_tp_stiff_n']:.1f} N (a lower arm, "
        f"{obstacle['body_region_n_per_m'] / 1e3:g} N/mm); the box rigid: ratio "
        f"{obstacle['rigid']['ratio']:.2f}"
    )
    for path in write_hammer(report, out):
        console.print(f"wrote {path}")


@friendly
def reproduce_all(
    out: Annotated[Path, typer.Option(help="Output folder: index.html, report.md, <robot>/.")],
    robot: Annotated[
        list[str] | None,
        typer.Option(help="A robot of the registry (repeat; default both).", metavar="<robot>"),
    ] = None,
    workers: Annotated[int, typer.Option(help="Processes, one robot each (1: in this one).")] = 2,
    engine: EngineOpt = "exact",
    results: Annotated[
        Path | None,
        typer.Option(help="Also write the table as a page of docs/ (docs/results.md)."),
    ] = None,
) -> None:
    """Experiments 1-3 on both robots, and the report beside the paper (Fig. 2-6)."""
    from server.reports.model import ROBOTS, Event
    from server.reports.render import results_markdown
    from server.reports.suite import run_all, write_all
    from server.reports.versus import compare

    robots = tuple(robot) if robot else ROBOTS
    columns = (
        SpinnerColumn(),
        TextColumn("{task.description:<10}"),
        TextColumn("{task.fields[experiment]:<7}"),
        TextColumn("{task.completed:>3.0f} executions"),
        TextColumn("{task.fields[info]}"),
        TimeElapsedColumn(),
    )
    done: list[str] = []
    with Progress(*columns, console=console, transient=True) as progress:
        tasks = {r: progress.add_task(r, total=None, experiment="", info="waiting") for r in robots}

        def on_event(event: Event) -> None:
            task = tasks[event.robot]
            if event.kind == "start":
                progress.update(task, experiment=event.experiment, info="")
            elif event.kind == "execution":
                info = f"e_p {event.e_p:.4f} m, mean {event.mean_error_m * 1e3:.3f} mm"
                progress.update(task, advance=1, info=info)
            else:
                done.append(f"{event.robot} {event.experiment}: {event.seconds:.1f} s")
                progress.console.print(done[-1])

        report = run_all(out, robots=robots, engine=engine, workers=workers, on_event=on_event)
    comparison = compare(report)
    table = Table("", "paper", *report.robots, show_lines=True)
    for row in comparison.rows:
        table.add_row(row.label, row.paper, *row.measured)
    print_table(console, table)
    plural = "es" * (report.workers != 1)
    console.print(f"all: {report.wall_s:.1f} s wall time, {report.workers} worker process{plural}")
    for path in write_all(report, out):
        console.print(f"wrote {path}")
    if results is not None:
        command = _command_line(out, robot, workers, engine, results)
        page = results_markdown(
            report, comparison, command=command, commit=_commit(results), out_dir=str(out)
        )
        results.parent.mkdir(parents=True, exist_ok=True)
        results.write_text(page)
        console.print(f"wrote {results}")
    for failed in report.failed:
        console.print(f"[red]failed:[/red] {failed.robot} {failed.name}: {failed.error}")
    if report.failed:
        raise typer.Exit(code=1)


def _command_line(
    out: Path, robot: list[str] | None, workers: int, engine: str, results: Path
) -> str:
    """The ``cmpdb reproduce all`` call that wrote a results page, its defaults left out."""
    argv = ["cmpdb", "reproduce", "all", "--out", str(out)]
    for name in robot or ():
        argv += ["--robot", name]
    if workers != 2:
        argv += ["--workers", str(workers)]
    if engine != "exact":
        argv += ["--engine", engine]
    return " ".join([*argv, "--results", str(results)])


def _commit(results: Path) -> str:
    """The checkout's commit (short), "+ uncommitted changes" when tracked files other than
    ``results`` (the page being rewritten) differ from it, or "unknown" outside a git
    checkout (an installed package)."""
    import subprocess

    root = Path(__file__).resolve().parents[3]

    def git(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, timeout=10
        )

    page = results.resolve()
    others = [f":(exclude){page.relative_to(root)}"] if page.is_relative_to(root) else []
    try:
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode != 0:
            return "unknown"
        dirty = git("diff", "--quiet", "HEAD", "--", ".", *others).returncode != 0
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head.stdout.strip() + (" + uncommitted changes" if dirty else "")
