"""The database's learned CMPs of one robot and query space, as GPR examples (eq. 15-16).

The one place that decides which rows are examples: learned, in the space, and with a TP
learned under the robot's current gains on an exact engine, on the robot's current model
(its ``model_sha256``: ``server.jobs.gains``).
``learned_examples`` reads them all (a learn job); ``ExampleReader`` reads the same set
round after round, loading only new and changed rows (an expand job); ``LearnedSource`` is
the same set as the ``GprCache``'s ``ExampleSource`` (POST /generalize), read incrementally.
A row becomes an example in ``db.repository.generalize.learned_example``.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy.orm import Session

from db.engine import Database
from db.models import CmpRecord
from db.repository import generalize as queries
from db.robot_models import DatabaseRobots, load_in_session
from server.jobs.gains import compatible, same_model
from server.learning.cmp import Cmp
from server.learning.gpr.space import QuerySpace
from server.learning.robots import ImpedanceGains
from server.learning.sim.plan import ExecutionPlan


class NoExamplesError(LookupError):
    """Learned CMPs exist, but none of them may be generalized under the current gains."""


@dataclass(frozen=True)
class ExampleSelection:
    """The examples, and how many learned rows were left out for another model's hash."""

    examples: list[Cmp]
    other_model: int


def select_examples(
    db: Database,
    *,
    robot: str,
    space: QuerySpace,
    exclude_id: int | None = None,
    gains: ImpedanceGains | None = None,
) -> ExampleSelection:
    """Learned CMPs of ``robot`` in ``space`` whose TPs were learned under ``gains`` (default:
    the robot's low preset) on an exact engine and on the robot's model
    (``server.jobs.gains.compatible``)."""
    arm = DatabaseRobots(db).load_robot(robot)
    gains = arm.gains["low"] if gains is None else gains
    sha256 = arm.model_sha256
    with db.read() as session:
        rows = queries.learned_cmps(
            session, robot=robot, query_space=space.name, query_dim=space.n_dims
        )
        rows = [row for row in rows if row.id != exclude_id and row.tp]
        examples = [
            queries.learned_example(row) for row in rows if compatible(row.gains, gains, sha256)
        ]
        other = sum(1 for row in rows if not same_model(row.gains, sha256))
    return ExampleSelection(examples, other)


@dataclass(frozen=True)
class _Loaded:
    """What a learned row contributes, as of its ``version``."""

    version: int
    gains: Mapping[str, Any] | None
    example: Cmp | None  # None: outside the space's dimension or without a TP


class ExampleReader:
    """``select_examples`` for the rounds of one job: the same examples in the same order (by
    id), but each round loads only the rows added or changed (a new ``version``) since the
    last one. An expand job of n queries would otherwise load O(n^2) rows.
    The robot's gains and model are read every round, as ``select_examples`` reads them.
    """

    def __init__(self, db: Database, *, robot: str, space: QuerySpace) -> None:
        self._db, self._robot, self._space = db, robot, space
        self._rows: dict[int, _Loaded] = {}

    def select(self) -> ExampleSelection:
        arm = DatabaseRobots(self._db).load_robot(self._robot)
        gains, sha256 = arm.gains["low"], arm.model_sha256
        space = self._space
        with self._db.read() as session:
            revisions = queries.learned_revisions(
                session, robot=self._robot, query_space=space.name
            )
            stale = {
                key
                for key, version in revisions.items()
                if key not in self._rows or self._rows[key].version != version
            }
            fresh = (
                queries.learned_cmps_by_id(
                    session, robot=self._robot, query_space=space.name, ids=stale
                )
                if stale
                else []
            )
            for row in fresh:
                usable = row.query_dim == space.n_dims and bool(row.tp)
                example = queries.learned_example(row) if usable else None
                self._rows[row.id] = _Loaded(int(row.version), row.gains, example)
        # Deleted or no longer learned; or gone between the two reads (a backend that reads
        # each statement's own snapshot), which the next round would otherwise not see.
        gone = stale.difference(row.id for row in fresh)
        for key in [key for key in self._rows if key not in revisions or key in gone]:
            del self._rows[key]
        rows = [self._rows[key] for key in sorted(self._rows)]
        rows = [row for row in rows if row.example is not None]
        examples = [cast(Cmp, row.example) for row in rows if compatible(row.gains, gains, sha256)]
        other = sum(1 for row in rows if not same_model(row.gains, sha256))
        return ExampleSelection(examples, other)


def learned_examples(
    db: Database,
    *,
    robot: str,
    space: QuerySpace,
    exclude_id: int | None = None,
    gains: ImpedanceGains | None = None,
) -> list[Cmp]:
    """``select_examples(...).examples``."""
    return select_examples(
        db, robot=robot, space=space, exclude_id=exclude_id, gains=gains
    ).examples


def regressing_with(examples: Sequence[Cmp], plan: ExecutionPlan) -> list[Cmp]:
    """The examples whose DMP and TP have the shapes of ``plan``'s (joints x bases).

    Eq. 16 regresses the weights of every example together, so a database that also holds
    CMPs made with other basis counts (a POST /cmps with ``n_basis``) cannot be one GPR; an
    expand job generalizes from the examples its own movements can use, instead of failing
    every query.
    """
    dmp = plan.dmp
    return [
        cmp
        for cmp in examples
        if cmp.dmp.w.shape == dmp.w.shape and cmp.tp is not None and cmp.tp.n_basis == plan.n_basis
    ]


class LearnedSource:
    """The learned CMPs of one robot and space as the cache's ``ExampleSource``: keys are row
    ids, revisions row versions (every ORM update bumps one), so after a write only the new
    and changed rows are loaded and the cached model is updated, not refitted.

    ``load`` raises NoExamplesError when no learned row is compatible with the robot's gains.
    """

    def __init__(self, session: Session, robot: str, query_space: str) -> None:
        self._session, self._robot, self._space = session, robot, query_space
        self._count = 0
        #: The rows of the last ``load``, in order: examples[i] of an error is records[i].
        self.records: list[CmpRecord] = []

    def revisions(self) -> dict[Hashable, Hashable]:
        found = queries.learned_revisions(self._session, robot=self._robot, query_space=self._space)
        self._count = len(found)
        return {key: version for key, version in found.items()}

    def load(self, keys: Sequence[Hashable]) -> list[tuple[Hashable, Cmp]]:
        # Only TPs learned for the robot's current controller (exact eq. 7, same gains) and
        # on its current model.
        arm = load_in_session(self._session, self._robot)
        low, sha256 = arm.gains["low"], arm.model_sha256
        wanted = {cast(int, key) for key in keys}  # the ids revisions() gave
        rows = queries.learned_cmps_by_id(
            self._session, robot=self._robot, query_space=self._space, ids=wanted
        )
        order = {key: i for i, key in enumerate(keys)}
        rows.sort(key=lambda row: order[row.id])
        self.records = [row for row in rows if compatible(row.gains, low, sha256)]
        if not self.records and len(wanted) >= self._count:
            raise NoExamplesError(
                f"robot {self._robot!r} has no learned CMPs in query space {self._space!r} "
                "whose TPs were learned on an exact engine with its current gains and model"
            )
        return [
            (record.id, queries.learned_example(record, i)) for i, record in enumerate(self.records)
        ]
