"""What ``cmpdb reproduce all`` reports: the runs of experiments 1-3 per robot
(:class:`AllReport`) and the progress events of a run. The types only: running them is
``suite.py``; the table, the deviations and the pages read these (``versus.py``,
``deviations.py``, ``render.py``)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

ROBOTS = ("coman_arm", "iiwa14")
EXPERIMENTS = ("reach", "expand", "hammer")


@dataclass(frozen=True)
class Event:
    """``kind``: ``start`` / ``done`` of an experiment, or one ``execution`` of its learning
    (``e_p`` [m], ``mean_error_m`` [m]); ``seconds`` on ``done``."""

    robot: str
    experiment: str
    kind: str
    e_p: float = float("nan")
    mean_error_m: float = float("nan")
    seconds: float = float("nan")


@dataclass(frozen=True)
class ExperimentRun:
    """One experiment on one robot: its protocol's ``to_dict()`` (empty on error), the files
    written (relative to the output folder), wall time [s], and the learning executions
    behind it with the robot time they take (executions x movement duration, [s])."""

    robot: str
    name: str
    seconds: float
    data: dict[str, Any] = field(repr=False)
    files: tuple[str, ...]
    learning_executions: int = 0
    robot_time_s: float = 0.0
    error: str | None = None


@dataclass(frozen=True)
class RobotRun:
    robot: str
    #: Model facts the report's deviations quote: dof, friction range [N m], low K_p [N/m].
    model: dict[str, float]
    experiments: tuple[ExperimentRun, ...]

    def get(self, name: str) -> ExperimentRun | None:
        return next((e for e in self.experiments if e.name == name), None)


@dataclass(frozen=True)
class AllReport:
    runs: tuple[RobotRun, ...]
    wall_s: float
    workers: int
    engine: str
    #: os.getloadavg() when the run ended: other work on the cores stretches wall_s.
    load_average: tuple[float, ...] = ()

    @property
    def robots(self) -> tuple[str, ...]:
        return tuple(run.robot for run in self.runs)

    @property
    def failed(self) -> list[ExperimentRun]:
        return [e for run in self.runs for e in run.experiments if e.error is not None]

    def to_dict(self) -> dict[str, Any]:
        return {
            "wall_s": self.wall_s,
            "workers": self.workers,
            "engine": self.engine,
            "load_average": list(self.load_average),
            "runs": [asdict(run) for run in self.runs],
        }
