"""``cmpdb reproduce all``: experiments 1-3 on every robot, one process per robot, and the
report that sets them beside the paper (``report.md``, ``index.html``, ``report.json``).

Each worker runs reach (Exp. 1), expand (Exp. 2) and hammer (Exp. 3, with the unforeseen
obstacle) for one robot exactly as ``cmpdb reproduce reach|expand|hammer`` do, and writes
their JSON and PNGs into ``DIR/<robot>/``. Progress comes back as :class:`Event` records
through ``on_event``; only the runner (the CLI) prints.

The cold learning of Exp. 2 and the reaches of Exp. 1 are the same 8 movements on the same
engine and gains, and come out identical (checked: the report lists it). They are not shared:
run_expand learns its cold set itself, and reusing it would save ~1 s of a ~15 s run.
"""

from __future__ import annotations

import json
import multiprocessing
import os
import queue
import time
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.learning.errors import InvalidInputError
from server.reports.model import EXPERIMENTS, ROBOTS, AllReport, Event, ExperimentRun, RobotRun
from server.reports.render import html_report, markdown_report
from server.reports.versus import compare

if TYPE_CHECKING:
    from server.learning.learner import IterationLog
    from server.learning.robots import Robot

#: Registry names that are an arm in a scene (the hammer protocol loads them itself).
SCENE_SUFFIXES = ("_hammer", "_obstacle")

# The experiments and robots (MuJoCo) and the figure writers (pyplot) are imported in the
# functions that run them, not to dodge a cycle: importing this module (the CLI, a report
# written from stored runs) loads neither, and a spawned worker loads them when it runs.

OnEvent = Callable[[Event], None]
OnLog = Callable[["IterationLog"], None]
#: What an experiment's runner returns: (to_dict(), files written, learning executions,
#: their robot time [s]).
Produced = tuple[dict[str, Any], list[Path], int, float]


def _reach(arm: Robot, folder: Path, engine: str, nthread: int, log: OnLog) -> Produced:
    from server.experiments.reach import run_reach
    from server.reports.reach import write_reach

    report = run_reach(arm, engine=engine, nthread=nthread, iter_callback=lambda *a: log(a[-1]))
    n = sum(r.executions for r in report.results)
    time_s = sum(r.executions * p.tau_s for r, p in zip(report.results, report.plans, strict=True))
    return report.to_dict(), write_reach(report, folder), n, time_s


def _expand(arm: Robot, folder: Path, engine: str, nthread: int, log: OnLog) -> Produced:
    from server.experiments.expand import run_expand
    from server.reports.expand import write_expand

    del engine  # run_expand runs the exact engine only
    report = run_expand(arm, nthread=nthread, iter_callback=lambda *a: log(a[-1]))
    results = [*report.cold, *(s.result for s in report.warm), report.interior.result]
    n = sum(r.executions for r in results)
    return report.to_dict(), write_expand(report, folder), n, n * report.plans[0].tau_s


def _hammer(arm: Robot, folder: Path, engine: str, nthread: int, log: OnLog) -> Produced:
    from server.experiments.hammer import run_hammer
    from server.reports.hammer import write_hammer

    del nthread  # one movement: nothing to spread over threads
    report = run_hammer(arm, engine=engine, iter_callback=lambda *a: log(a[-1]))
    n = report.learning.executions
    return (
        report.to_dict(),
        write_hammer(report, folder),
        n,
        n * report.plan.n_steps * report.plan.dt_s,
    )


_RUNNERS = {"reach": _reach, "expand": _expand, "hammer": _hammer}


def _model_facts(arm: Robot) -> dict[str, float]:
    friction = arm.model.dof_frictionloss
    return {
        "dof": float(arm.dof),
        "friction_min_nm": float(friction.min()),
        "friction_max_nm": float(friction.max()),
        "low_kp_n_per_m": float(arm.gains["low"].kp_n_per_m),
    }


def run_robot(
    robot: str, out_dir: Path, *, engine: str = "exact", nthread: int = 1, emit: OnEvent
) -> RobotRun:
    """Experiments 1-3 on ``robot``, files under ``out_dir/robot``. An experiment that raises
    is recorded with its error and the next one runs: the report shows what fits."""
    from server.learning.robots import load_robot  # MuJoCo: see the module's top

    arm = load_robot(robot)
    folder = out_dir / robot
    runs = []
    for name in EXPERIMENTS:
        emit(Event(robot, name, "start"))

        def log(entry: IterationLog, name: str = name) -> None:
            emit(Event(robot, name, "execution", float(entry.e_p), float(entry.mean_error_m)))

        started = time.perf_counter()
        try:
            data, paths, n, robot_time_s = _RUNNERS[name](arm, folder, engine, nthread, log)
            files = tuple(str(Path(p).relative_to(out_dir)) for p in paths)
            run = ExperimentRun(robot, name, 0.0, data, files, n, robot_time_s)
        except Exception as exc:  # one failing experiment must not hide the others
            run = ExperimentRun(robot, name, 0.0, {}, (), error=f"{type(exc).__name__}: {exc}")
        seconds = time.perf_counter() - started
        emit(Event(robot, name, "done", seconds=seconds))
        runs.append(replace(run, seconds=seconds))
    return RobotRun(robot, _model_facts(arm), tuple(runs))


_QUEUE: Any = None


def _init_worker(events: Any) -> None:
    global _QUEUE
    _QUEUE = events


def _run_in_worker(robot: str, out_dir: Path, engine: str, nthread: int) -> RobotRun:
    try:
        return run_robot(robot, out_dir, engine=engine, nthread=nthread, emit=_QUEUE.put)
    except Exception as exc:  # CmpError's arguments do not survive the pickle back
        raise RuntimeError(f"{robot}: {type(exc).__name__}: {exc}") from None


def _pump(events: Any, on_event: OnEvent, futures: list[Future[RobotRun]]) -> None:
    """Hand the workers' events to ``on_event`` until every worker is done and the queue
    has stayed empty for a moment (its feeder thread may still be flushing the last)."""
    while True:
        try:
            on_event(events.get(timeout=0.2))
        except queue.Empty:
            if all(f.done() for f in futures):
                return


def run_all(
    out_dir: Path,
    *,
    robots: tuple[str, ...] = ROBOTS,
    engine: str = "exact",
    workers: int = 2,
    on_event: OnEvent | None = None,
) -> AllReport:
    """Every robot's experiments, ``workers`` processes at a time (1: in this process).

    Engines get one thread per worker's share of the cores: two processes of two threads
    each on two cores would only take turns.
    """
    from server.learning.robots.registry import list_robots  # MuJoCo: see the module's top

    arms = [r for r in list_robots() if not r.endswith(SCENE_SUFFIXES)]
    unknown = [r for r in robots if r not in arms]
    if unknown:
        raise InvalidInputError("robot", f"not an arm of the registry: {unknown}; arms: {arms}")
    emit = on_event or (lambda _: None)
    out_dir.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    workers = max(1, min(workers, len(robots)))
    nthread = max(1, (os.cpu_count() or 1) // workers)
    if workers == 1:
        runs = [run_robot(r, out_dir, engine=engine, nthread=nthread, emit=emit) for r in robots]
    else:
        # spawn: the parent may hold threads (a progress display), which fork would copy mid-state.
        context = multiprocessing.get_context("spawn")
        events = context.Queue()
        with ProcessPoolExecutor(
            workers, mp_context=context, initializer=_init_worker, initargs=(events,)
        ) as pool:
            futures = [pool.submit(_run_in_worker, r, out_dir, engine, nthread) for r in robots]
            _pump(events, emit, futures)
            runs = [f.result() for f in futures]
    wall_s = time.perf_counter() - started
    return AllReport(tuple(runs), wall_s, workers, engine, tuple(os.getloadavg()))


def write_all(report: AllReport, out_dir: Path) -> list[Path]:
    """``report.json`` (every figure), ``report.md`` and ``index.html`` (the table, the
    deviations and the figures, which lie next to it under ``<robot>/``)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    comparison = compare(report)
    paths = [out_dir / "report.json", out_dir / "report.md", out_dir / "index.html"]
    data = {**report.to_dict(), "table": [asdict(row) for row in comparison.rows]}
    data["deviations"] = list(comparison.deviations)
    paths[0].write_text(json.dumps(data, indent=2) + "\n")
    paths[1].write_text(markdown_report(report, comparison))
    paths[2].write_text(html_report(report, comparison))
    return paths
