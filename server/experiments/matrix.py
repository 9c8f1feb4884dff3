"""The learning matrix: a spread of the movements users bring, not one protocol.

Durations 0.3-5 s, amplitudes 2-25 cm, 3-D directions (z included), curved paths through a
via point, demonstrations sampled at 100 Hz to 1 kHz or non-uniformly, recordings with
sensor noise of 0.2-1 mm rms, two demonstrations of one movement that disagree by 1 cm (fitted
as one DMP), payloads 0-1.5 kg, starts 3-8 cm away from the robot's home end-effector position
in three directions (the others start there). Every execution starts at rest at the IK
posture of the DMP's start (``server.learning.workspace.start_posture``: home for a start at
home). ``run_matrix`` learns them all (side by side where they share a payload) and returns
one row per movement.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from server.learning.demonstration import Demonstration, fit_dmp
from server.learning.demos import min_jerk
from server.learning.dmp import Dmp
from server.learning.learner import IterationLog, LearningConfig, LearningResult, learn
from server.learning.robots import Robot
from server.learning.sim.factory import make_engine
from server.learning.sim.plan import ExecutionPlan
from server.learning.validation import FloatArray
from server.learning.workspace import start_posture


@dataclass(frozen=True)
class Movement:
    """A demonstration to learn: from ``start_m`` Shape (3,) away from home by ``offset_m``
    Shape (3,), ``via_m`` an optional Shape (3,) point (from the start) passed at mid-time,
    sampled at ``rate_hz`` (``jitter`` > 0: non-uniform sample times, each moved by up to
    ``jitter`` of a period), with Gaussian noise of ``noise_m`` rms per axis added. With
    ``disagree_m`` > 0 the movement is demonstrated twice, at 0.9 and 1.1 times
    ``duration_s``, bent apart sideways by ``disagree_m`` at mid-time (each +-half of it),
    and the two are fitted as one DMP (``fit_dmp``)."""

    name: str
    offset_m: tuple[float, float, float]
    duration_s: float = 1.0
    via_m: tuple[float, float, float] | None = None
    rate_hz: float = 1000.0
    jitter: float = 0.0
    payload_kg: float = 0.0
    start_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    noise_m: float = 0.0
    disagree_m: float = 0.0

    def demonstration(self, home_m: FloatArray, seed: int = 0) -> tuple[FloatArray, FloatArray]:
        """(times [s] Shape (n,), positions [m] Shape (n, 3)) of the demonstration (the
        first of two where they disagree)."""
        return self.demonstrations(home_m, seed)[0]

    def demonstrations(
        self, home_m: FloatArray, seed: int = 0
    ) -> list[tuple[FloatArray, FloatArray]]:
        """Each demonstration's (times [s] Shape (n,), positions [m] Shape (n, 3))."""
        if self.disagree_m <= 0.0:
            return [self._recording(home_m, self.duration_s, 0.0, seed)]
        return [
            self._recording(home_m, pace * self.duration_s, side * 0.5 * self.disagree_m, seed + i)
            for i, (pace, side) in enumerate(((0.9, 1.0), (1.1, -1.0)))
        ]

    def _recording(
        self, home_m: FloatArray, duration_s: float, bend_m: float, seed: int
    ) -> tuple[FloatArray, FloatArray]:
        n = round(duration_s * self.rate_hz)
        times = np.linspace(0.0, duration_s, n + 1)
        if self.jitter > 0.0:
            rng = np.random.default_rng(seed)
            inner = times[1:-1] + rng.uniform(-self.jitter, self.jitter, n - 1) / self.rate_hz
            times = np.concatenate([[0.0], np.sort(inner), [duration_s]])
        start = home_m + np.asarray(self.start_m)
        goal = start + np.asarray(self.offset_m)
        # A bump sin^2(pi u), from rest to rest, that reaches its peak at mid-time.
        bump = np.sin(np.pi * np.clip(times / duration_s, 0.0, 1.0))[:, None] ** 2
        path = min_jerk(times, duration_s, start, goal)
        if self.via_m is not None:  # the path bends through the via point without stopping
            path = path + bump * (start + np.asarray(self.via_m) - 0.5 * (start + goal))
        if bend_m != 0.0:
            path = path + bump * bend_m * _sideways(np.asarray(self.offset_m))
        if self.noise_m > 0.0:  # its own stream: the jitter's draws stay as they were
            path = path + np.random.default_rng([seed, 1]).normal(0.0, self.noise_m, path.shape)
        return times, path

    def dmp(self, robot: Robot) -> Dmp:
        demos = self.demonstrations(robot.home_ee_position_m())
        if len(demos) == 1:
            return Dmp.fit(*demos[0])
        return fit_dmp([Demonstration.of(t, y) for t, y in demos])[0]

    def plan(self, robot: Robot) -> ExecutionPlan:
        """The movement at the robot's step, from rest at the IK posture of its start."""
        dmp = self.dmp(robot)
        q0 = start_posture(robot, dmp.y0).require(f"{self.name}: y0")
        return ExecutionPlan(dmp, robot.timestep_s, q0_rad=q0)


def _sideways(offset_m: FloatArray) -> FloatArray:
    """A unit vector across ``offset_m`` Shape (3,): horizontal where the movement is not
    vertical."""
    across = np.cross(offset_m, (0.0, 0.0, 1.0))
    if np.linalg.norm(across) < 1e-6 * max(1e-9, float(np.linalg.norm(offset_m))):
        across = np.cross(offset_m, (1.0, 0.0, 0.0))
    return np.asarray(across / np.linalg.norm(across))


def movements() -> tuple[Movement, ...]:
    """The matrix. Every path stays inside both arms' workspaces (``workspace.check_path``
    from its start posture; tests/learning/test_matrix.py)."""
    return (
        Movement("reach 1 s x +14 cm", (0.14, 0.0, 0.0)),
        Movement("reach 1 s y -14 cm", (0.0, -0.14, 0.0)),
        Movement("reach 0.3 s 5 cm", (0.035, 0.035, 0.0), duration_s=0.3),
        Movement("reach 0.5 s 10 cm", (-0.07, 0.07, 0.0), duration_s=0.5),
        Movement("reach 2 s 14 cm", (0.1, -0.1, 0.0), duration_s=2.0),
        Movement("reach 3 s 14 cm", (0.0, 0.14, 0.0), duration_s=3.0),
        Movement("reach 5 s 14 cm", (0.1, 0.1, 0.0), duration_s=5.0),
        Movement("reach 1 s 2 cm", (0.0, 0.02, 0.0)),
        Movement("reach 1.5 s 25 cm", (0.0, -0.25, 0.0), duration_s=1.5),
        Movement("3-D 1 s up 10 cm", (0.0, 0.0, 0.10)),
        Movement("3-D 2 s down-out 12 cm", (0.07, -0.07, -0.07), duration_s=2.0),
        Movement("3-D 3 s slow 15 cm", (0.1, 0.05, 0.1), duration_s=3.0),
        Movement("arc 1 s via side", (0.14, 0.0, 0.0), via_m=(0.07, 0.06, 0.0)),
        Movement("arc 2 s via up", (0.0, 0.14, 0.0), duration_s=2.0, via_m=(0.0, 0.07, 0.08)),
        Movement("demo 100 Hz 1 s", (0.1, 0.1, 0.0), rate_hz=100.0),
        Movement("demo 250 Hz 2 s", (-0.1, 0.0, 0.05), duration_s=2.0, rate_hz=250.0),
        Movement("demo non-uniform 1 s", (0.0, -0.1, 0.05), rate_hz=500.0, jitter=0.4),
        Movement(
            "noisy 0.2 mm 100 Hz arc 2 s",
            (0.12, 0.0, 0.0),
            duration_s=2.0,
            via_m=(0.06, 0.05, 0.03),
            rate_hz=100.0,
            noise_m=0.2e-3,
        ),
        Movement(
            "noisy 0.5 mm 250 Hz 2 s",
            (-0.1, 0.0, 0.05),
            duration_s=2.0,
            rate_hz=250.0,
            noise_m=0.5e-3,
        ),
        Movement(
            "noisy 1 mm 1 kHz arc 1.5 s",
            (0.0, 0.12, 0.0),
            duration_s=1.5,
            via_m=(0.05, 0.06, 0.04),
            noise_m=1e-3,
        ),
        Movement("two demos 1 cm apart, 1 s reach", (0.12, 0.0, 0.0), disagree_m=0.01),
        Movement(
            "two demos 1 cm apart, 2 s arc, 0.5 mm noise",
            (0.0, -0.12, 0.0),
            duration_s=2.0,
            via_m=(0.0, -0.06, 0.05),
            rate_hz=250.0,
            noise_m=0.5e-3,
            disagree_m=0.01,
        ),
        Movement("payload 0.5 kg 1 s", (0.14, 0.0, 0.0), payload_kg=0.5),
        Movement("payload 1 kg 2 s", (0.0, 0.14, 0.0), duration_s=2.0, payload_kg=1.0),
        Movement("payload 1.5 kg 1 s", (0.1, -0.1, 0.0), payload_kg=1.5),
        Movement("start +x 3 cm, 1 s reach", (0.0, 0.1, 0.0), start_m=(0.03, 0.0, 0.0)),
        Movement(
            "start -y 5 cm, 1.5 s reach",
            (0.1, 0.0, 0.05),
            duration_s=1.5,
            start_m=(0.0, -0.05, 0.0),
        ),
        Movement(
            "start +z 8 cm, 2 s reach", (0.07, -0.07, 0.0), duration_s=2.0, start_m=(0.0, 0.0, 0.08)
        ),
    )


@dataclass(frozen=True)
class MatrixRow:
    movement: Movement
    result: LearningResult

    def to_dict(self) -> dict[str, Any]:
        r = self.result
        return {
            "movement": self.movement.name,
            "converged": r.converged,
            "executions": r.executions,
            "iterations": r.iterations,
            "initial_mean_error_mm": r.trace[0].mean_error_m * 1e3,
            "final_mean_error_mm": r.final.mean_error_m * 1e3,
            "stop_reason": r.stop_reason,
        }


def run_matrix(
    robot: Robot,
    selection: Sequence[Movement] | None = None,
    *,
    engine: str = "exact",
    config: LearningConfig | None = None,
    nthread: int = 1,
    iter_callback: Callable[[int, int, IterationLog], None] | None = None,
    gain_floor: bool = False,
) -> list[MatrixRow]:
    """Learn every movement from a zero TP; movements of one payload share a batch.
    ``gain_floor``: the engine's opt-in floor of one execution's eq. 10 gain (False: the
    paper's eq. 10-11; docs/decisions/execution-gain-floor.md)."""
    chosen = tuple(selection) if selection is not None else movements()
    rows: dict[int, MatrixRow] = {}
    for payload in sorted({m.payload_kg for m in chosen}):
        members = [i for i, m in enumerate(chosen) if m.payload_kg == payload]
        plans = [chosen[i].plan(robot) for i in members]
        with make_engine(
            robot, engine, payload_kg=payload, nthread=nthread, gain_floor=gain_floor
        ) as sim:
            results = learn(sim, plans, config=config, iter_callback=iter_callback)
        for i, result in zip(members, results, strict=True):
            rows[i] = MatrixRow(chosen[i], result)
    return [rows[i] for i in range(len(chosen))]
