"""POST /generalize: GPR over the learned CMPs of one robot and query space (eq. 15-16).

The fitted model is kept in the app's ``GprCache`` under the version token of those CMPs
(``db.repository.generalize``): a query costs one aggregate read and one prediction. After a
learned CMP of that robot and space was added, changed or removed (by any process: the token
is read from the database on every request), the next query reads the (id, version) of the
learned rows, loads only the new and changed ones and updates the cached model; the cache
refits from scratch only when it cannot (see ``server.learning.gpr.cache``).
"""

from __future__ import annotations

import re
from typing import Annotated, NoReturn

from fastapi import APIRouter, Depends, HTTPException, Request, Response
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from db.errors import RecordNotFoundError
from db.models import CmpStatus, Provenance, Role
from db.repository import cmps as repo
from db.repository import generalize as queries
from db.repository.generalize import LearnedSpace
from server.api.auth import Reader, forbid_unless
from server.api.deps import CatalogDep, DatabaseDep, on_database
from server.api.schemas.common import problem_responses
from server.api.schemas.generalize import GeneralizationPublic, GeneralizeRequest
from server.jobs.examples import LearnedSource, NoExamplesError
from server.learning.cmp import Cmp
from server.learning.errors import InvalidInputError
from server.learning.generalize import (
    GprCache,
    GprModel,
    QuerySpace,
    space_for,
)

router = APIRouter(prefix="/generalize", tags=["generalize"])

_EXAMPLE_INDEX = re.compile(r"examples\[(\d+)\]")


async def get_gpr_cache(request: Request) -> GprCache:
    cache: GprCache = request.app.state.gpr_cache
    return cache


GprCacheDep = Annotated[GprCache, Depends(get_gpr_cache)]


@router.post(
    "",
    response_model=GeneralizationPublic,
    responses={201: {"model": GeneralizationPublic}, **problem_responses(404, 409, 413, 422)},
)
async def estimate(
    body: GeneralizeRequest,
    database: DatabaseDep,
    catalog: CatalogDep,
    cache: GprCacheDep,
    response: Response,
    principal: Reader,
) -> Response | GeneralizationPublic:
    """Estimate DMP and TP for ``query`` from the robot's learned CMPs (200), or store the
    estimate as an untrained CMP with provenance ``generalized`` (``persist``: 201)."""
    if body.persist:  # a plain query only reads
        forbid_unless(principal, Role.WRITER, "generalize with persist")
    if body.robot not in catalog.names():
        raise RecordNotFoundError("robot", body.robot)
    if not body.persist:  # the hot path: a model already fitted, no worker thread on SQLite
        answer = await on_database(database, _cached_answer, database, cache, body)
        if answer is not None:
            return Response(answer, media_type="application/json")
    # A fit, an update or a write: in a worker thread, never on the event loop.
    return await run_in_threadpool(_estimate, body, database, cache, response)


def _cached_answer(database: Database, cache: GprCache, body: GeneralizeRequest) -> bytes | None:
    """The answer's JSON when the model at the current version is cached, else None."""
    with database.read() as session:
        learned = _resolve_space(session, body)
    space = space_for(learned.name, _checked_dim(body, learned))
    model = cache.cached(body.robot, space, learned.version)
    if model is None:
        return None
    result = model.predict(body.query).to_dict()
    public = GeneralizationPublic(
        robot=body.robot, query_space=learned.name, query=body.query, id=None, **result
    )
    return public.model_dump_json().encode()


def _estimate(
    body: GeneralizeRequest, database: Database, cache: GprCache, response: Response
) -> GeneralizationPublic:
    # A read session: a cached query must not take SQLite's write lock.
    with database.read() as session:
        learned = _resolve_space(session, body)
        space = space_for(learned.name, _checked_dim(body, learned))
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


def _checked_dim(body: GeneralizeRequest, learned: LearnedSpace) -> int:
    if len(body.query) != learned.dim:
        raise InvalidInputError(
            "query",
            f"has {len(body.query)} dimensions; query space {learned.name!r} of robot "
            f"{body.robot!r} has {learned.dim}",
        )
    return learned.dim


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
    source = LearnedSource(session, robot, learned.name)
    try:
        return cache.get_from(robot, space, learned.version, source)
    except NoExamplesError as exc:
        _conflict(str(exc))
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
        _conflict(
            f"the learned CMPs of robot {robot!r} in query space {learned.name!r} cannot be "
            f"generalized together: {field}: {exc.message}"
        )


def _conflict(detail: str) -> NoReturn:
    raise HTTPException(status_code=409, detail=detail)
