"""The contract of a ``job_iterations`` row: its metric columns and its trajectory JSON.

This is the one place both are spelled. The job runner writes them
(``server.jobs.progress``), the repository stores them (``db.repository.jobs``), the API,
the SSE stream, the viewer and resume read them back. The metric names are the columns of
``db.models.JobIterationRecord`` (a test holds the two equal); the trajectory's keys are
the JSON that rows already hold, so ``to_dict`` of this type and ``dict`` readers of old
rows agree.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from server.learning.errors import InvalidInputError
from server.learning.validation import FloatArray, finite_array, positive

if TYPE_CHECKING:
    from server.learning.learner import IterationLog


@dataclass(frozen=True)
class IterationMetrics:
    """One execution's scalars, eq. 14 and its diagnostics; every one finite.

    ``e_p`` summed tracking error [m]; ``mean_error_m``, ``max_error_m``, ``final_error_m``
    [m]; ``peak_torque_nm`` the largest |tau| of any joint [N m]; ``peak_contact_force_n``
    the largest net contact force with the scene [N] (0: no contact).
    """

    e_p: float
    mean_error_m: float
    max_error_m: float
    final_error_m: float
    peak_torque_nm: float
    peak_contact_force_n: float = 0.0

    def __post_init__(self) -> None:
        for name in METRIC_FIELDS:
            value = getattr(self, name)
            try:
                number = float(value)
            except (TypeError, ValueError):
                raise InvalidInputError(f"metrics.{name}", f"not a number: {value!r}") from None
            if not np.isfinite(number):
                raise InvalidInputError(f"metrics.{name}", f"must be finite, got {value!r}")
            object.__setattr__(self, name, number)

    def to_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in METRIC_FIELDS}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> IterationMetrics:
        """Raises InvalidInputError naming ``metrics.<key>`` for a missing or bad value;
        ``peak_contact_force_n`` may be left out (0)."""
        missing = [name for name in REQUIRED_METRIC_FIELDS if name not in data]
        if missing:
            raise InvalidInputError(f"metrics.{missing[0]}", "missing")
        return cls(**{name: data[name] for name in METRIC_FIELDS if name in data})

    @classmethod
    def from_log(cls, log: IterationLog) -> IterationMetrics:
        return cls(
            e_p=log.e_p,
            mean_error_m=log.mean_error_m,
            max_error_m=log.max_error_m,
            final_error_m=log.final_error_m,
            peak_torque_nm=float(np.max(log.peak_torque_nm)),
            peak_contact_force_n=log.peak_contact_force_n,
        )


#: The metric columns of an iteration row, in order (the API and the SSE event carry them).
METRIC_FIELDS = tuple(f.name for f in fields(IterationMetrics))
#: The ones a writer must give (the others default to 0).
REQUIRED_METRIC_FIELDS = tuple(f.name for f in fields(IterationMetrics) if f.default is MISSING)


def _optional(name: str, value: ArrayLike | None, shape: tuple[int | None, ...]) -> Any:
    return None if value is None else finite_array(name, value, shape)


@dataclass(frozen=True)
class IterationTrajectory:
    """The decimated execution of one iteration, as ``job_iterations.trajectory`` holds it.

    ``times_s`` Shape (n,) [s]; ``positions_m`` Shape (n, 3) [m] the end-effector path,
    base frame; ``desired_m`` Shape (n, 3) [m] p_d at those samples; ``qpos`` Shape (n, nq).
    ``tp_executed_w`` Shape (M, N) [N m] the TP the execution ran with (the row's ``tp_w``
    is the updated one the next starts from; None in rows older than it), with
    ``tp_tau_s`` [s] and ``tp_alpha_s`` of eq. 9 (shared by both TPs). ``met``: e_p < e_c;
    ``learned``: eq. 10-11 ran; ``converged``: the execution learning ended on (rows older
    than the check execution carry ``met`` only, which then stands for it).
    ``contact_force_n`` Shape (n,) [N], per sample (None: no contact); ``contact_points_m``
    Shape (c, 3) [m], base frame (None: not recorded).
    """

    times_s: FloatArray
    positions_m: FloatArray
    desired_m: FloatArray
    qpos: FloatArray
    tp_tau_s: float
    tp_alpha_s: float
    tp_executed_w: FloatArray | None = None
    met: bool = False
    learned: bool = True
    converged: bool = False
    contact_force_n: FloatArray | None = None
    contact_points_m: FloatArray | None = None

    def __post_init__(self) -> None:
        times = finite_array("trajectory.times_s", self.times_s, (None,))
        n = times.size
        checked = {
            "times_s": times,
            "positions_m": finite_array("trajectory.positions_m", self.positions_m, (n, 3)),
            "desired_m": finite_array("trajectory.desired_m", self.desired_m, (n, 3)),
            "qpos": finite_array("trajectory.qpos", self.qpos, (n, None)),
            "tp_tau_s": positive("trajectory.tp_tau_s", self.tp_tau_s),
            "tp_alpha_s": positive("trajectory.tp_alpha_s", self.tp_alpha_s),
            "tp_executed_w": _optional(
                "trajectory.tp_executed_w", self.tp_executed_w, (None, None)
            ),
            "contact_force_n": _optional("trajectory.contact_force_n", self.contact_force_n, (n,)),
            "contact_points_m": _optional(
                "trajectory.contact_points_m", self.contact_points_m, (None, 3)
            ),
        }
        for name, value in checked.items():
            object.__setattr__(self, name, value)
        for name in ("met", "learned", "converged"):
            object.__setattr__(self, name, bool(getattr(self, name)))

    def to_dict(self) -> dict[str, Any]:
        """The JSON of the row; the optional arrays only when present."""
        data: dict[str, Any] = {
            "times_s": self.times_s.tolist(),
            "positions_m": self.positions_m.tolist(),
            "desired_m": self.desired_m.tolist(),
            "qpos": self.qpos.tolist(),
            "tp_tau_s": self.tp_tau_s,
            "tp_alpha_s": self.tp_alpha_s,
            "met": self.met,
            "learned": self.learned,
            "converged": self.converged,
        }
        for name in ("tp_executed_w", "contact_force_n", "contact_points_m"):
            value = getattr(self, name)
            if value is not None:
                data[name] = value.tolist()
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> IterationTrajectory:
        """Rows of every version: the keys added later default as old rows mean them.
        Raises InvalidInputError naming ``trajectory.<key>`` for a missing or bad value."""
        for key in ("times_s", "positions_m", "desired_m", "qpos", "tp_tau_s", "tp_alpha_s"):
            if key not in data:
                raise InvalidInputError(f"trajectory.{key}", "missing")
        met = bool(data.get("met", False))
        return cls(
            times_s=data["times_s"],
            positions_m=data["positions_m"],
            desired_m=data["desired_m"],
            qpos=data["qpos"],
            tp_tau_s=data["tp_tau_s"],
            tp_alpha_s=data["tp_alpha_s"],
            tp_executed_w=data.get("tp_executed_w"),
            met=met,
            learned=bool(data.get("learned", True)),
            converged=bool(data.get("converged", met)),
            contact_force_n=data.get("contact_force_n"),
            contact_points_m=data.get("contact_points_m"),
        )

    @classmethod
    def from_log(cls, log: IterationLog, desired_m: ArrayLike) -> IterationTrajectory:
        """What a runner stores of ``log``: ``desired_m`` Shape (n, 3), p_d at its samples.
        The TP timing is that of the next TP (the executed one where learning stopped)."""
        tp = log.tp_next if log.tp_next is not None else log.tp
        return cls(
            times_s=log.times_s,
            positions_m=log.path_m,
            desired_m=np.asarray(desired_m, dtype=np.float64),
            qpos=log.qpos,
            tp_executed_w=log.tp.w,
            tp_tau_s=tp.tau_s,
            tp_alpha_s=tp.alpha_s,
            met=log.met,
            learned=log.learned,
            converged=log.converged,
            # scenes with contact only: the viewer's force chart
            contact_force_n=log.contact_force_n if log.peak_contact_force_n > 0.0 else None,
        )
