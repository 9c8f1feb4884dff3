"""What the live view reads: job summaries and per-iteration frames, behind a small protocol.

The jobs layer implements :class:`ViewerProvider` (from the database); tests and in-process
runners use :class:`InMemoryProvider`. Frames are plain frozen values checked at construction,
so the viewer never draws a NaN or a path of the wrong shape.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
from numpy.typing import ArrayLike

from db.vocabulary import ACTIVE_JOB_STATUSES
from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, finite, finite_array, increasing_times, positive

if TYPE_CHECKING:
    from server.learning.learner import IterationLog


@dataclass(frozen=True)
class JobSummary:
    id: str
    robot: str
    status: str
    iterations_done: int

    @property
    def finished(self) -> bool:
        return self.status not in ACTIVE_JOB_STATUSES


@dataclass(frozen=True)
class IterationFrame:
    """One learning execution as drawn: the path it took, its pose samples and its TP.

    ``times_s`` Shape (n,) [s]; ``path_m`` Shape (n, 3) [m] end-effector path, base frame;
    ``qpos`` Shape (n, nq); ``desired_m`` Shape (k, 3) [m] p_d of the DMP, base frame;
    ``tp_w`` Shape (M, N) TP weights (eq. 8) with ``tp_tau_s`` and ``tp_alpha_s`` (eq. 9).
    ``final``: this is the learned execution (the converging one, or the last one).
    ``contact_force_n`` Shape (n,) [N], |net contact force| on the robot from the scene at
    each sample (None: not recorded); ``contact_points_m`` Shape (c, 3) [m], base frame,
    where contacts began (None: taken from ``path_m`` where the force rises from 0).
    """

    job_id: str
    plan_index: int
    iteration: int
    e_p: float
    mean_error_m: float
    times_s: FloatArray
    path_m: FloatArray
    qpos: FloatArray
    desired_m: FloatArray
    tp_w: FloatArray
    tp_tau_s: float
    tp_alpha_s: float
    final: bool = False
    contact_force_n: FloatArray | None = None
    contact_points_m: FloatArray | None = None

    def __post_init__(self) -> None:
        if self.plan_index < 0:
            raise InvalidInputError("plan_index", f"must be >= 0, got {self.plan_index}")
        if self.iteration < 0:
            raise InvalidInputError("iteration", f"must be >= 0, got {self.iteration}")
        times = increasing_times("times_s", self.times_s)
        n = times.size
        tp_w = finite_array("tp_w", self.tp_w, (None, None))
        if tp_w.shape[1] < 2:  # eq. 8 normalizes over >= 2 bases
            raise InvalidInputError("tp_w", f"needs >= 2 bases, got {tp_w.shape}")
        checked = {
            "times_s": times,
            "path_m": finite_array("path_m", self.path_m, (n, 3)),
            "qpos": finite_array("qpos", self.qpos, (n, None)),
            "desired_m": finite_array("desired_m", self.desired_m, (None, 3)),
            "tp_w": tp_w,
            "e_p": finite("e_p", self.e_p),
            "mean_error_m": finite("mean_error_m", self.mean_error_m),
            "tp_tau_s": positive("tp_tau_s", self.tp_tau_s),
            "tp_alpha_s": positive("tp_alpha_s", self.tp_alpha_s),
        }
        if self.contact_force_n is not None:
            force = finite_array("contact_force_n", self.contact_force_n, (n,))
            if np.any(force < 0.0):
                raise InvalidInputError("contact_force_n", "a force magnitude must be >= 0")
            checked["contact_force_n"] = force
        if self.contact_points_m is not None:
            points = finite_array("contact_points_m", self.contact_points_m, (None, 3))
            checked["contact_points_m"] = points
        for name, value in checked.items():
            object.__setattr__(self, name, value)

    @property
    def impact_points_m(self) -> FloatArray:
        """Where contacts began, base frame [m]. Shape (c, 3); (0, 3) without contact."""
        if self.contact_points_m is not None:
            return self.contact_points_m
        if self.contact_force_n is None:
            return np.zeros((0, 3))
        touching = self.contact_force_n > 0.0
        onsets = np.flatnonzero(touching & ~np.concatenate([[False], touching[:-1]]))
        return np.asarray(self.path_m[onsets])

    @property
    def key(self) -> tuple[int, int]:
        return (self.plan_index, self.iteration)

    @classmethod
    def from_log(
        cls,
        job_id: str,
        plan_index: int,
        log: IterationLog,
        desired_m: ArrayLike,
        *,
        final: bool = False,
    ) -> IterationFrame:
        """Adapt a learner record (``learn(..., iter_callback=...)``) into a frame."""
        return cls(
            job_id=job_id,
            plan_index=plan_index,
            iteration=log.index,
            e_p=log.e_p,
            mean_error_m=log.mean_error_m,
            times_s=log.times_s,
            path_m=log.path_m,
            qpos=log.qpos,
            desired_m=np.asarray(desired_m, dtype=np.float64),
            tp_w=log.tp.w,
            tp_tau_s=log.tp.tau_s,
            tp_alpha_s=log.tp.alpha_s,
            final=final,
            # as the jobs layer stores it: only executions that touched the scene
            contact_force_n=log.contact_force_n if log.peak_contact_force_n > 0.0 else None,
        )


class ViewerProvider(Protocol):
    def jobs(self) -> list[JobSummary]:
        """Every job the viewer may show, oldest first."""
        ...

    def frames(self, job_id: str, after: int = -1) -> list[IterationFrame]:
        """Frames of ``job_id`` with ``iteration > after``, by (iteration, plan_index)."""
        ...


class InMemoryProvider:
    """A thread-safe :class:`ViewerProvider` fed by the code that runs the learner."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._jobs: dict[str, JobSummary] = {}
        self._frames: dict[str, list[IterationFrame]] = {}

    def add(self, job: JobSummary, frame: IterationFrame | None = None) -> None:
        """Insert or update ``job``; append ``frame`` (its ``job_id`` must match)."""
        if frame is not None and frame.job_id != job.id:
            raise InvalidInputError("frame.job_id", f"{frame.job_id!r} is not job {job.id!r}")
        with self._lock:
            self._jobs[job.id] = job
            frames = self._frames.setdefault(job.id, [])
            if frame is not None:
                frames.append(frame)
                frames.sort(key=lambda f: (f.iteration, f.plan_index))

    def jobs(self) -> list[JobSummary]:
        with self._lock:
            return list(self._jobs.values())

    def frames(self, job_id: str, after: int = -1) -> list[IterationFrame]:
        with self._lock:
            return [f for f in self._frames.get(job_id, []) if f.iteration > after]
