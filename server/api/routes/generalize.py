"""POST /generalize: GPR over the learned CMPs of one robot and query space (eq. 15-16).

Thin over ``server.services.generalize``: the hot path (a model already fitted) runs on the
event loop on SQLite (``on_database``), anything that fits, updates or writes in a worker
thread.
"""

from __future__ import annotations

from functools import partial
from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from starlette.concurrency import run_in_threadpool

from db.models import Role
from server.api.auth import Reader, forbid_unless
from server.api.deps import CatalogDep, DatabaseDep, on_database
from server.api.schemas.common import problem_responses
from server.api.schemas.generalize import GeneralizationPublic, GeneralizeRequest
from server.learning.errors import InvalidInputError
from server.learning.generalize import GprCache
from server.services import generalize as service

router = APIRouter(prefix="/generalize", tags=["generalize"])


async def get_gpr_cache(request: Request) -> GprCache:
    cache: GprCache = request.app.state.gpr_cache
    return cache


GprCacheDep = Annotated[GprCache, Depends(get_gpr_cache)]


@router.post(
    "",
    response_model=GeneralizationPublic,
    responses={201: {"model": GeneralizationPublic}, **problem_responses(409, 413, 422)},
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
    if body.robot not in catalog.names():  # a name in a body: 422, as everywhere (404: paths)
        raise InvalidInputError("robot", f"unknown robot {body.robot!r}")
    if not body.persist:  # the hot path: no worker thread on SQLite, no response validation
        cached = await on_database(
            database,
            partial(service.cached_estimate, database, cache),
            robot=body.robot,
            query=body.query,
            query_space=body.query_space,
        )
        if cached is not None:
            return Response(_public(cached).model_dump_json(), media_type="application/json")
    answer = await run_in_threadpool(
        partial(
            service.estimate,
            database,
            cache,
            robot=body.robot,
            query=body.query,
            query_space=body.query_space,
            persist=body.persist,
            name=body.name,
            load_robot=catalog.registry.load_robot,
        )
    )
    if answer.cmp_id is not None:
        response.status_code = 201
        response.headers["Location"] = f"/api/v1/cmps/{answer.cmp_id}"
    return _public(answer)


def _public(answer: service.Generalization) -> GeneralizationPublic:
    return GeneralizationPublic(
        robot=answer.robot,
        query_space=answer.query_space,
        query=answer.query,
        id=answer.cmp_id,
        **answer.result,
    )
