"""Creating a CMP from recorded demonstrations: fit one DMP to them (eq. 2-6, with the
core's ``fit_dmp``), store it untrained, with its fit report.

Errors name the field of the request: ``demonstrations.<i>.times`` for the i-th recording
(``demonstration.times`` when the request gave the single ``demonstration``), ``query``,
``smoothing``, ``n_basis``. Nothing is written before every check has passed, and the caller
commits only what succeeded.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any, Protocol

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

#: One recording as the request holds it: (times [s] Shape (n,), positions [m] Shape (n, 3)).
Recording = tuple[ArrayLike, ArrayLike]


class RobotRow(Protocol):
    """What a CMP's robot row needs (``server.learning.robots.Robot`` and the API's
    description both have it)."""

    @property
    def name(self) -> str: ...
    @property
    def dof(self) -> int: ...
    @property
    def joint_names(self) -> Sequence[str]: ...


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
    robot: RobotRow,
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
    with its fit report; flushed, not committed."""
    dmp, fit = fit_recordings(recordings, field=field, n_basis=n_basis, smoothing=smoothing)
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
