"""Creating a CMP from recorded demonstrations: fit one DMP to them (eq. 2-6, with the
core's ``fit_dmp``), find where its executions start, store it untrained, with its fit report.

A CMP stores its start posture (``start_qpos``): the IK posture of its DMP's start y0
(``server.learning.workspace``). It is computed when the CMP is created and refused, with
the first sample that fails and why, when the arm cannot reach the start or follow the
path; every job then starts its executions there.

Errors name the field of the request: ``demonstrations.<i>.times`` for the i-th recording
(``demonstration.times`` when the request gave the single ``demonstration``), ``query``,
``smoothing``, ``n_basis``. Nothing is written before every check has passed, and the caller
commits only what succeeded.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from sqlalchemy.orm import Session

from db.models import CmpRecord, Provenance
from db.repository import cmps as repo
from db.repository.robots import ensure_robot
from server.learning.cmp import Cmp
from server.learning.demonstration import Demonstration, FitReport, fit_dmp
from server.learning.dmp import Dmp
from server.learning.dmp_fit import Smoothing
from server.learning.errors import InvalidInputError
from server.learning.kinematics import ReachFailure
from server.learning.robots import Robot
from server.learning.validation import finite_array
from server.learning.workspace import START_TOLERANCE_M, check_movement, start_posture

#: One recording as the request holds it: (times [s] Shape (n,), positions [m] Shape (n, 3)).
Recording = tuple[ArrayLike, ArrayLike]


def fit_recordings(
    recordings: Sequence[Recording],
    *,
    field: str = "demonstrations",
    n_basis: int = 30,
    smoothing: Smoothing = "auto",
) -> tuple[Dmp, FitReport]:
    """One DMP fitted to every recording, and its report; InvalidInputError names
    ``field.<i>.times`` / ``.positions`` (``field`` "demonstration": a single one,
    ``demonstration.times``)."""
    with _request_fields(field):
        demos = []
        for i, (times, positions) in enumerate(recordings):
            with _prefixed(f"demonstrations.{i}"):
                demos.append(Demonstration.of(times, positions))
        return fit_dmp(demos, n_basis=n_basis, smoothing=smoothing)


def create_cmp(
    session: Session,
    robot: Robot,
    *,
    name: str,
    query: Sequence[float],
    query_space: str,
    recordings: Sequence[Recording],
    field: str = "demonstrations",
    n_basis: int = 30,
    smoothing: Smoothing = "auto",
    metadata: Mapping[str, Any] | None = None,
) -> CmpRecord:
    """An untrained CMP of ``robot`` (no TP yet) whose DMP is fitted to ``recordings``,
    with its fit report and its start posture; flushed, not committed. InvalidInputError
    naming ``field`` when the arm cannot reach the start or follow the path."""
    dmp, fit = fit_recordings(recordings, field=field, n_basis=n_basis, smoothing=smoothing)
    times_s = recordings[0][0] if len(recordings) == 1 else None  # to name its sample
    start_qpos = reachable_start_qpos(robot, dmp, field=field, times_s=times_s)
    try:
        cmp = Cmp(dmp=dmp, tp=None, c=query, metadata=dict(metadata or {}))  # type: ignore[arg-type]
    except InvalidInputError as exc:
        field_name = "query" if _core(exc.field) == "c" else exc.field
        raise InvalidInputError(field_name, exc.message) from None
    ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=list(robot.joint_names))
    return repo.create_cmp(
        session,
        robot=robot.name,
        name=name,
        cmp=cmp,
        query_space=query_space,
        provenance=Provenance.ZERO,
        fit=fit,
        start_qpos=start_qpos,
    )


@contextmanager
def _prefixed(prefix: str) -> Iterator[None]:
    """A Demonstration's own fields ("times", "positions") under ``prefix``."""
    try:
        yield
    except InvalidInputError as exc:
        raise InvalidInputError(f"{prefix}.{_core(exc.field)}", exc.message) from None


@contextmanager
def _request_fields(field: str) -> Iterator[None]:
    """The core's names of a fit's fields as the request has them: the recordings are
    ``demonstrations.<i>`` to the core; a fit that fails as a whole ("positions": weights
    beyond their bound) is about the recordings; ``field`` "demonstration" is the one
    recording of the old form."""
    try:
        yield
    except InvalidInputError as exc:
        name = _core(exc.field)
        if name in ("positions", "times"):
            name = "demonstrations" if field != "demonstration" else f"demonstration.{name}"
        elif field == "demonstration" and name.startswith("demonstrations"):
            name = "demonstration" + name.removeprefix("demonstrations").removeprefix(".0")
        raise InvalidInputError(name, exc.message) from None


def _core(field: str) -> str:
    """A core field without its note: "positions (duration)" -> "positions"."""
    return field.split(" (", 1)[0]


def reachable_start_qpos(
    robot: Robot, dmp: Dmp, *, field: str, times_s: ArrayLike | None = None
) -> list[float]:
    """The start posture of a new CMP of ``dmp`` on ``robot`` Shape (nq,) [rad], as stored;
    InvalidInputError naming ``field`` when the arm cannot reach the start or follow the
    path. ``times_s``: the demonstration's sample times, to name its sample that fails."""
    check = check_movement(robot, dmp)
    if check.failure is not None:
        raise InvalidInputError(field, unreachable_demonstration(robot, check.failure, times_s))
    return [float(q) for q in check.q0_rad]


def unreachable_demonstration(
    robot: Robot, failure: ReachFailure, times_s: ArrayLike | None = None
) -> str:
    """What a person reads when ``robot`` cannot run a demonstrated movement: the
    demonstration's sample nearest in time to the DMP's failing sample, and why."""
    where = failure.message()
    if failure.index == 0:
        return f"{robot.name} cannot reach the start of the movement: {where}"
    if times_s is None or failure.time_s is None:
        return f"{robot.name} cannot follow the movement: the DMP's path at {where}"
    times = np.asarray(times_s, dtype=np.float64)
    times = times - times[0]
    sample = int(np.argmin(np.abs(times - failure.time_s)))
    return (
        f"{robot.name} cannot follow the demonstration from its sample {sample} "
        f"(t = {times[sample]:.3f} s) on: the DMP's path at {where}"
    )


def imported_start_qpos(robot: Robot, dmp: Dmp, start_qpos: ArrayLike | None) -> list[float] | None:
    """An imported CMP's start posture: the one given (Shape (nq,), inside the joint ranges,
    its end effector within START_TOLERANCE_M of the DMP's y0; else InvalidInputError naming
    ``start_qpos``), else the IK posture of y0, or None where the arm cannot reach it. An
    import stores what it is given, as before start postures: a job refuses the movement
    the arm cannot run, naming the sample that fails."""
    if start_qpos is None:
        start = start_posture(robot, dmp.y0)
        return [float(q) for q in start.qpos] if start.reached else None
    q = finite_array("start_qpos", start_qpos, (robot.model.nq,))
    lo, hi = robot.model.jnt_range.T
    limited = robot.model.jnt_limited.astype(bool)
    if np.any(limited & ((q < lo) | (q > hi))):
        raise InvalidInputError("start_qpos", f"lies outside {robot.name}'s joint ranges")
    gap_m = float(np.linalg.norm(robot.ee_position_m(q) - dmp.y0))
    if gap_m > START_TOLERANCE_M:
        raise InvalidInputError(
            "start_qpos",
            f"puts the end effector {gap_m * 1e3:.2f} mm from the DMP's start y0; a start "
            f"posture reaches it within {START_TOLERANCE_M * 1e3:g} mm",
        )
    return [float(v) for v in q]
