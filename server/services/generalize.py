"""Generalization (eq. 15-16) over the learned CMPs of one robot and query space.

The fitted model is kept in a ``GprCache`` under the version token of those CMPs
(``db.repository.generalize``): a query costs one aggregate read and one prediction. After a
learned CMP of that robot and space was added, changed or removed (by any process: the token
is read from the database on every call), the next query reads the (id, version) of the
learned rows, loads only the new and changed ones and updates the cached model; the cache
refits from scratch only when it cannot (see ``server.learning.gpr.cache``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session

from db.engine import Database
from db.models import CmpStatus, Provenance
from db.repository import cmps as repo
from db.repository import generalize as queries
from db.repository.generalize import LearnedSpace
from server.jobs.gpr_examples import LearnedSource, NoExamplesError
from server.learning.cmp import MAX_ABS_QUERY, Cmp
from server.learning.errors import InvalidInputError
from server.learning.generalize import GprCache, GprModel, space_for
from server.learning.robots import Robot
from server.learning.validation import bounded_array
from server.learning.workspace import start_posture

_EXAMPLE_INDEX = re.compile(r"examples\[(\d+)\]")


class NothingToGeneralizeError(Exception):
    """The stored CMPs cannot answer: none learned, or none that regress together (409)."""


@dataclass(frozen=True)
class Generalization:
    """The estimate at ``query`` (``result``: ``GprEstimate.to_dict()``) and, when it was
    stored, its CMP id."""

    robot: str
    query_space: str
    query: list[float]
    result: dict[str, Any]
    cmp_id: int | None = None


def cached_estimate(
    database: Database,
    cache: GprCache,
    *,
    robot: str,
    query: Sequence[float],
    query_space: str | None,
) -> Generalization | None:
    """The estimate when the model at the current version is cached, else None: never fits,
    so a caller on an event loop may ask this first."""
    with database.read() as session:
        learned = resolve_space(session, robot=robot, query=query, query_space=query_space)
    model = cache.cached(robot, space_for(learned.name, learned.dim), learned.version)
    if model is None:
        return None
    result = model.predict(list(query)).to_dict()
    return Generalization(robot, learned.name, list(query), result)


def estimate(
    database: Database,
    cache: GprCache,
    *,
    robot: str,
    query: Sequence[float],
    query_space: str | None,
    persist: bool = False,
    name: str | None = None,
    load_robot: Callable[[str], Robot] | None = None,
) -> Generalization:
    """The estimate at ``query``, fitting or updating the cached model as needed; with
    ``persist`` it is stored as an untrained CMP with provenance ``generalized``, with the
    start posture of its DMP where ``load_robot`` gives the robot and the arm reaches the
    start (else none: a job computes it, and refuses a movement the arm cannot run)."""
    # A read session: a cached query must not take SQLite's write lock.
    with database.read() as session:
        learned = resolve_space(session, robot=robot, query=query, query_space=query_space)
        model = _model(session, cache, robot, learned)
    estimate = model.predict(list(query))
    answer = Generalization(robot, learned.name, list(query), estimate.to_dict())
    if not persist:
        return answer
    metadata = {**estimate.cmp.metadata, "std_scalar": estimate.std_scalar}
    cmp = Cmp(dmp=estimate.cmp.dmp, tp=estimate.cmp.tp, c=estimate.cmp.c, metadata=metadata)
    start_qpos = None
    if load_robot is not None:
        start = start_posture(load_robot(robot), cmp.dmp.y0)
        start_qpos = start.qpos.tolist() if start.reached else None
    with database.transaction() as session:
        record = repo.create_cmp(
            session,
            robot=robot,
            name=name or f"generalized {learned.name} {[round(q, 4) for q in query]}",
            cmp=cmp,
            query_space=learned.name,
            provenance=Provenance.GENERALIZED,
            status=CmpStatus.UNTRAINED,
            start_qpos=start_qpos,
        )
        cmp_id = record.id
    return Generalization(robot, learned.name, list(query), answer.result, cmp_id)


def resolve_space(
    session: Session, *, robot: str, query: Sequence[float], query_space: str | None
) -> LearnedSpace:
    """The learned space named, or the only one the query fits; NothingToGeneralizeError when
    there is nothing to generalize from, InvalidInputError("query_space"/"query") when the
    choice is wrong."""
    bounded_array("query", query, (None,), MAX_ABS_QUERY, "")  # nonsense is a 422, stored or not
    spaces = queries.learned_spaces(session, robot=robot)
    if query_space is not None:
        chosen = next((learned for learned in spaces if learned.name == query_space), None)
        if chosen is not None:
            return _checked_dim(chosen, robot, query)
        known = queries.robot_query_spaces(session, robot=robot)
        if query_space in known or not known:
            raise NothingToGeneralizeError(
                f"robot {robot!r} has no learned CMPs in query space {query_space!r}: "
                "nothing to generalize from"
            )
        raise InvalidInputError(
            "query_space",
            f"robot {robot!r} has no CMPs in query space {query_space!r}; "
            f"its spaces: {', '.join(known)}",
        )
    if not spaces:
        raise NothingToGeneralizeError(
            f"robot {robot!r} has no learned CMPs: nothing to generalize from"
        )
    if len(spaces) == 1:
        return _checked_dim(spaces[0], robot, query)
    matching = [learned for learned in spaces if learned.dim == len(query)]
    listed = ", ".join(f"{learned.name} ({learned.dim}-D)" for learned in spaces)
    if len(matching) == 1:
        return matching[0]
    if not matching:
        raise InvalidInputError(
            "query",
            f"has {len(query)} dimensions; no learned space of robot {robot!r} has that "
            f"many: {listed}",
        )
    raise InvalidInputError(
        "query_space", f"ambiguous for a {len(query)}-D query; name one of: {listed}"
    )


def _checked_dim(learned: LearnedSpace, robot: str, query: Sequence[float]) -> LearnedSpace:
    if len(query) != learned.dim:
        raise InvalidInputError(
            "query",
            f"has {len(query)} dimensions; query space {learned.name!r} of robot {robot!r} "
            f"has {learned.dim}",
        )
    return learned


def _model(session: Session, cache: GprCache, robot: str, learned: LearnedSpace) -> GprModel:
    source = LearnedSource(session, robot, learned.name)
    space = space_for(learned.name, learned.dim)
    try:
        return cache.get_from(robot, space, learned.version, source)
    except NoExamplesError as exc:
        raise NothingToGeneralizeError(str(exc)) from None
    except InvalidInputError as exc:
        # Stored CMPs that cannot be regressed together (different basis counts, gains of
        # the DMP...): a conflict in the data, not a bad request.
        records = source.records
        field = _EXAMPLE_INDEX.sub(
            lambda m: (
                f"CMP {records[int(m.group(1))].id}"
                if int(m.group(1)) < len(records)
                else m.group(0)
            ),
            exc.field,
        )
        raise NothingToGeneralizeError(
            f"the learned CMPs of robot {robot!r} in query space {learned.name!r} cannot be "
            f"generalized together: {field}: {exc.message}"
        ) from None
