"""POST /generalize: GPR over the learned CMPs of one robot and query space (eq. 15-16).

The fitted model is kept in the app's ``GprCache`` under the version token of those CMPs
(``db.repository.generalize``): a query costs one aggregate read and one prediction, and the
model is refitted only after a learned CMP of that robot and space was added, changed or
removed (by any process: the token is read from the database on every request).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import Annotated, NoReturn

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from sqlalchemy.orm import Session

from db.errors import RecordNotFoundError
from db.models import CmpRecord, CmpStatus, Provenance
from db.repository import cmps as repo
from db.repository import generalize as queries
from db.repository.generalize import LearnedSpace
from server.api.deps import CatalogDep, DatabaseDep
from server.api.schemas.common import problem_responses
from server.api.schemas.generalize import GeneralizationPublic, GeneralizeRequest
from server.jobs.gains import compatible
from server.learning.cmp import Cmp
from server.learning.dmp import Dmp
from server.learning.errors import InvalidInputError
from server.learning.generalize import (
    GOAL_DURATION_PAYLOAD,
    GOAL_OFFSET_2D,
    GOAL_OFFSET_3D,
    QUERY_SPACE_KEY,
    GprCache,
    GprModel,
    QuerySpace,
)
from server.learning.robots import load_robot
from server.learning.tp import TorquePrimitive

router = APIRouter(prefix="/generalize", tags=["generalize"])

#: Spaces whose dimensions have names; any other (name, dim) gets dimensions c0, c1, ...
KNOWN_SPACES = {
    (space.name, space.n_dims): space
    for space in (GOAL_OFFSET_2D, GOAL_OFFSET_3D, GOAL_DURATION_PAYLOAD)
}
_EXAMPLE_INDEX = re.compile(r"examples\[(\d+)\]")


async def get_gpr_cache(request: Request) -> GprCache:
    cache: GprCache = request.app.state.gpr_cache
    return cache


GprCacheDep = Annotated[GprCache, Depends(get_gpr_cache)]


def query_space_value(name: str, dim: int) -> QuerySpace:
    """The learning core's QuerySpace for a database space (name, dimension)."""
    known = KNOWN_SPACES.get((name, dim))
    return known if known is not None else QuerySpace(name, tuple(f"c{i}" for i in range(dim)))


@router.post(
    "",
    response_model=GeneralizationPublic,
    responses={201: {"model": GeneralizationPublic}, **problem_responses(404, 409, 413, 422)},
)
def generalize(
    body: GeneralizeRequest,
    database: DatabaseDep,
    catalog: CatalogDep,
    cache: GprCacheDep,
    response: Response,
) -> GeneralizationPublic:
    """Estimate DMP and TP for ``query`` from the robot's learned CMPs (200), or store the
    estimate as an untrained CMP with provenance ``generalized`` (``persist``: 201)."""
    if body.robot not in catalog.names():
        raise RecordNotFoundError("robot", body.robot)
    # A read session: a cached query must not take SQLite's write lock.
    with database.read() as session:
        learned = _resolve_space(session, body)
        if len(body.query) != learned.dim:
            raise InvalidInputError(
                "query",
                f"has {len(body.query)} dimensions; query space {learned.name!r} of robot "
                f"{body.robot!r} has {learned.dim}",
            )
        space = query_space_value(learned.name, learned.dim)
        model = _model(session, cache, body.robot, space, learned)
    estimate = model.predict(body.query)
    result = estimate.to_dict()
    cmp_id = None
    if body.persist:
        metadata = {**estimate.cmp.metadata, "std_scalar": estimate.std_scalar}
        cmp = Cmp(dmp=estimate.cmp.dmp, tp=estimate.cmp.tp, c=estimate.cmp.c, metadata=metadata)
        name = body.name or f"generalized {learned.name} {[round(q, 4) for q in body.query]}"
        with database.transaction() as write_session:
            record = repo.create_cmp(
                write_session,
                robot=body.robot,
                name=name,
                cmp=cmp,
                query_space=learned.name,
                provenance=Provenance.GENERALIZED,
                status=CmpStatus.UNTRAINED,
            )
            cmp_id = record.id
        response.status_code = 201
        response.headers["Location"] = f"/api/v1/cmps/{cmp_id}"
    return GeneralizationPublic(
        robot=body.robot, query_space=learned.name, query=body.query, id=cmp_id, **result
    )


def _resolve_space(session: Session, body: GeneralizeRequest) -> LearnedSpace:
    """The learned space the request names, or the default; 409 when there is nothing to
    generalize from, InvalidInputError("query_space"/"query") when the choice is wrong."""
    spaces = queries.learned_spaces(session, robot=body.robot)
    if body.query_space is not None:
        for learned in spaces:
            if learned.name == body.query_space:
                return learned
        known = queries.robot_query_spaces(session, robot=body.robot)
        if body.query_space in known or not known:
            _conflict(
                f"robot {body.robot!r} has no learned CMPs in query space "
                f"{body.query_space!r}: nothing to generalize from"
            )
        raise InvalidInputError(
            "query_space",
            f"robot {body.robot!r} has no CMPs in query space {body.query_space!r}; "
            f"its spaces: {', '.join(known)}",
        )
    if not spaces:
        _conflict(f"robot {body.robot!r} has no learned CMPs: nothing to generalize from")
    if len(spaces) == 1:
        return spaces[0]
    matching = [learned for learned in spaces if learned.dim == len(body.query)]
    listed = ", ".join(f"{learned.name} ({learned.dim}-D)" for learned in spaces)
    if len(matching) == 1:
        return matching[0]
    if not matching:
        raise InvalidInputError(
            "query",
            f"has {len(body.query)} dimensions; no learned space of robot "
            f"{body.robot!r} has that many: {listed}",
        )
    raise InvalidInputError(
        "query_space", f"ambiguous for a {len(body.query)}-D query; name one of: {listed}"
    )


def _model(
    session: Session, cache: GprCache, robot: str, space: QuerySpace, learned: LearnedSpace
) -> GprModel:
    records: list[CmpRecord] = []

    def load_examples() -> Sequence[Cmp]:
        # Only TPs learned for the robot's current controller (exact eq. 7, same gains).
        low = load_robot(robot).gains["low"]
        rows = queries.learned_cmps(session, robot=robot, query_space=learned.name)
        records.extend(row for row in rows if compatible(row.gains, low))
        if not records:
            _conflict(
                f"robot {robot!r} has no learned CMPs in query space {learned.name!r} whose TPs "
                "were learned on an exact engine with its current gains"
            )
        return [_example(record, index) for index, record in enumerate(records)]

    try:
        return cache.get(robot, space, learned.version, load_examples)
    except InvalidInputError as exc:
        # Stored CMPs that cannot be regressed together (different basis counts, gains of
        # the DMP...): a conflict in the data, not a bad request.
        field = _EXAMPLE_INDEX.sub(
            lambda m: (
                f"CMP {records[int(m.group(1))].id}"
                if int(m.group(1)) < len(records)
                else m.group(0)
            ),
            exc.field,
        )
        _conflict(
            f"the learned CMPs of robot {robot!r} in query space {learned.name!r} cannot be "
            f"generalized together: {field}: {exc.message}"
        )


def _example(record: CmpRecord, index: int) -> Cmp:
    """A learned row as a GPR example. The row's query_space column is the authority on its
    space (one dimension per robot and space is enforced on write), so a space recorded in
    the free metadata is dropped rather than allowed to contradict it."""
    if record.tp is None:
        raise InvalidInputError(f"examples[{index}].tp", "missing on a learned CMP")
    metadata = {key: value for key, value in record.meta.items() if key != QUERY_SPACE_KEY}
    return Cmp(
        dmp=Dmp.from_dict(record.dmp),
        tp=TorquePrimitive.from_dict(record.tp),
        c=record.query,  # type: ignore[arg-type]  # Cmp converts the list to an array
        metadata=metadata,
    )


def _conflict(detail: str) -> NoReturn:
    raise HTTPException(status_code=409, detail=detail)
