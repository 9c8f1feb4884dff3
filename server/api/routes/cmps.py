"""/cmps: create from demonstrations, list, read, patch (optimistic), delete, trajectory."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response
from starlette.concurrency import run_in_threadpool

from db.engine import Database
from db.models import CmpRecord, CmpStatus
from db.repository import cmp_queries as queries
from db.repository import cmps as repo
from db.repository.access import record_event
from db.repository.jobs import unfinished_jobs_of_cmp
from server.api.auth import WRITE_ACCESS, Admin
from server.api.cache import PublicJsonCache
from server.api.convert import cmp_public
from server.api.deps import (
    CacheDep,
    CatalogDep,
    DatabaseDep,
    ReadSessionDep,
    SessionDep,
    on_database,
)
from server.api.errors import QueryParameterError
from server.api.schemas.cmps import (
    MAX_SAMPLES,
    CmpCreate,
    CmpPublic,
    CmpsPublic,
    CmpStatusName,
    CmpUpdate,
    TrajectoryPublic,
)
from server.api.schemas.common import MAX_ROW_ID, RowId, RowOffset, problem_responses
from server.learning.dmp import Dmp
from server.services import cmps as cmps_service

router = APIRouter(prefix="/cmps", tags=["cmps"])
#: Largest page of GET /cmps.
MAX_PAGE = 500
#: OpenAPI link from a created CMP to the job that learns its TP (clients and schemathesis'
#: stateful phase follow it; GET/PATCH/DELETE /cmps/{cmp_id} it infers from the path).
_LEARN_LINK = {
    "links": {
        "LearnIt": {
            "operationRef": "#/paths/~1api~1v1~1jobs/post",
            "requestBody": {"type": "learn", "cmp_id": "$response.body#/id"},
        }
    }
}


@router.post(
    "",
    status_code=201,
    dependencies=WRITE_ACCESS,
    responses={201: _LEARN_LINK, **problem_responses(413, 422, 503)},
)
def create_cmp(
    body: CmpCreate, session: SessionDep, catalog: CatalogDep, response: Response
) -> CmpPublic:
    """Fit one DMP (eq. 2-6) to the demonstration(s) and store an untrained CMP (no TP yet)
    with its fit report and its start posture (the IK posture of the DMP's start); 422
    naming the demonstration(s) when the arm cannot reach its start or follow its path."""
    robot = catalog.describe(body.robot)
    field, demonstrations = body.recordings()
    record = cmps_service.create_cmp(
        session,
        catalog.registry.load_robot(robot.name),
        name=body.name,
        query=body.query,
        query_space=body.query_space,
        recordings=[(demo.times, demo.positions) for demo in demonstrations],
        field=field,
        n_basis=body.n_basis,
        smoothing=body.smoothing,
        metadata=body.metadata,
    )
    session.commit()
    response.headers["Location"] = f"/api/v1/cmps/{record.id}"
    return cmp_public(record)


@router.get("", response_model=CmpsPublic, responses=problem_responses(422))
async def list_cmps(
    database: DatabaseDep,
    catalog: CatalogDep,
    cache: CacheDep,
    robot: str | None = None,
    status: CmpStatusName | None = None,
    query_space: str | None = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: RowOffset = 0,
) -> Response:
    """One page of CMPs (full records) ordered by id; ``count`` covers all pages."""
    if robot is not None and robot not in catalog.names():
        raise QueryParameterError("robot", f"unknown robot {robot!r}")
    keys, count = await on_database(
        database,
        _page_keys,
        database,
        robot=robot,
        status=None if status is None else CmpStatus(status),
        query_space=query_space,
        limit=limit,
        offset=offset,
    )
    bodies = {cmp_id: cache.get(cmp_id, version) for cmp_id, version in keys}
    missing = [cmp_id for cmp_id, body in bodies.items() if body is None]
    if missing:  # up to a page of records to serialize: never on the event loop
        bodies.update(await run_in_threadpool(_fill, database, cache, missing))
    # Under READ COMMITTED (PostgreSQL) a row may be deleted between the two queries: it is
    # left out rather than answered from a stale cache entry.
    data = b",".join(body for body in bodies.values() if body is not None)
    return Response(b'{"data":[%b],"count":%d}' % (data, count), media_type="application/json")


def _page_keys(database: Database, **filters: Any) -> tuple[list[tuple[int, int]], int]:
    with database.read() as session:
        return queries.list_cmp_versions(session, **filters)


def _fill(database: Database, cache: PublicJsonCache, cmp_ids: list[int]) -> dict[int, bytes]:
    with database.read() as session:
        return {r.id: _cache_public(cache, r) for r in queries.get_cmps(session, cmp_ids=cmp_ids)}


@router.get("/{cmp_id}", response_model=CmpPublic, responses=problem_responses(404))
async def read_cmp(cmp_id: RowId, database: DatabaseDep, cache: CacheDep) -> Response:
    # The hot path: one integer from the database over a plain connection (no ORM session),
    # the body from memory (see api.cache).
    version = await on_database(database, _version, database, cmp_id)
    body = cache.get(cmp_id, version)
    if body is None:
        body = await run_in_threadpool(_record_body, database, cache, cmp_id)
    return Response(body, media_type="application/json")


def _version(database: Database, cmp_id: int) -> int:
    with database.engine.connect() as connection:
        return queries.get_cmp_version(connection, cmp_id=cmp_id)


def _record_body(database: Database, cache: PublicJsonCache, cmp_id: int) -> bytes:
    with database.read() as session:
        return _cache_public(cache, queries.get_cmp(session, cmp_id=cmp_id))


def _cache_public(cache: PublicJsonCache, record: CmpRecord) -> bytes:
    body = cmp_public(record).model_dump_json().encode()
    cache.put(record.id, record.version, body)
    return body


@router.patch("/{cmp_id}", dependencies=WRITE_ACCESS, responses=problem_responses(404, 409, 422))
def update_cmp(cmp_id: RowId, body: CmpUpdate, session: SessionDep) -> CmpPublic:
    """Rename or replace the metadata; 409 when ``version`` is not the current one."""
    record = repo.update_cmp(
        session,
        cmp_id=cmp_id,
        expected_version=body.version,
        name=body.name,
        metadata=body.metadata,
    )
    session.commit()
    return cmp_public(record)


@router.delete("/{cmp_id}", status_code=204, responses=problem_responses(404, 409))
def delete_cmp(
    cmp_id: RowId,
    session: SessionDep,
    principal: Admin,
    version: Annotated[
        int | None, Query(ge=1, le=MAX_ROW_ID, description="delete only at this version")
    ] = None,
) -> Response:
    """Delete a CMP (admin); the audit log keeps who did it and the CMP's name."""
    record = queries.get_cmp(session, cmp_id=cmp_id)
    using = unfinished_jobs_of_cmp(session, cmp_id=cmp_id)
    if using:
        # the job would fail when it stores its TP; the user decides: cancel, then delete
        jobs = ", ".join(str(job_id) for job_id in using)
        raise HTTPException(
            409, f"cmp {cmp_id} is in use by unfinished job(s) {jobs}: cancel first"
        )
    target = f"cmp {cmp_id}"
    detail = {"name": record.name, "robot": record.robot, "version": record.version}
    repo.delete_cmp(session, cmp_id=cmp_id, expected_version=version)
    record_event(session, actor=principal.actor, action="cmp.delete", target=target, **detail)
    session.commit()
    return Response(status_code=204)


@router.get("/{cmp_id}/trajectory", responses=problem_responses(404, 422))
def read_trajectory(
    cmp_id: RowId,
    session: ReadSessionDep,
    dt: Annotated[float, Query(gt=0.0, le=1.0, description="sample period [s]")] = 0.01,
) -> TrajectoryPublic:
    """Integrate the DMP (eq. 2-4) from the demonstration's start to its goal."""
    dmp = Dmp.from_dict(queries.get_cmp(session, cmp_id=cmp_id).dmp)
    if dmp.tau_s / dt > MAX_SAMPLES:
        raise QueryParameterError("dt", f"gives more than {MAX_SAMPLES} samples for tau")
    motion = dmp.rollout(dt)
    return TrajectoryPublic(
        times=motion.times_s.tolist(),
        positions=motion.p_d.tolist(),
        velocities=motion.p_dot_d.tolist(),
    )
