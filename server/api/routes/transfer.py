"""/cmps/{id}/export and /cmps/import: the exchange format of server.api.schemas.transfer."""

from __future__ import annotations

from fastapi import APIRouter, Response

from db.models import CmpStatus, Provenance
from db.repository import cmp_queries as queries
from db.repository import cmps as repo
from db.repository.robots import ensure_robot
from server.api.auth import WRITE_ACCESS
from server.api.convert import cmp_export, cmp_public
from server.api.deps import CatalogDep, ReadSessionDep, SessionDep
from server.api.errors import fields_renamed
from server.api.schemas.cmps import CmpPublic
from server.api.schemas.common import RowId, problem_responses
from server.api.schemas.transfer import CmpExport
from server.jobs.gains import check_gains_record
from server.learning.cmp import Cmp
from server.learning.demonstration import FitReport
from server.learning.tp import check_within_limits
from server.services.cmps import imported_start_qpos

#: An imported TP may ask up to this multiple of a motor's limit (learning stops at 1.5x).
IMPORT_TP_LIMIT_FACTOR = 10.0

router = APIRouter(prefix="/cmps", tags=["cmps"])


@router.post(
    "/import",
    status_code=201,
    dependencies=WRITE_ACCESS,
    responses=problem_responses(413, 422, 503),
)
def import_cmp(
    body: CmpExport, session: SessionDep, catalog: CatalogDep, response: Response
) -> CmpPublic:
    """Store an exported CMP as a new one (new id, version 1, provenance ``imported``); its
    ``start_qpos`` is checked when given, computed from the DMP's start when not (none when
    the arm cannot reach that start: a job then refuses the CMP, saying why)."""
    robot = catalog.describe(body.robot)
    document = body.model_dump(include={"dmp", "tp", "metadata"})
    document["c"] = body.query
    with fields_renamed({"c": "query"}):
        cmp = Cmp.from_dict(document)
    if cmp.tp is not None and cmp.tp.n_joints == robot.dof:  # create_cmp names a wrong shape
        limit_nm = catalog.registry.load_robot(robot.name).torque_limit_nm
        check_within_limits(cmp.tp, limit_nm, IMPORT_TP_LIMIT_FACTOR)
    if body.gains is not None:
        check_gains_record(body.gains)
    fit = None if body.fit is None else FitReport.from_dict(body.fit.model_dump())
    model = catalog.registry.load_robot(robot.name)
    start_qpos = imported_start_qpos(model, cmp.dmp, body.start_qpos)
    ensure_robot(session, name=robot.name, dof=robot.dof, joint_names=robot.joint_names)
    record = repo.create_cmp(
        session,
        robot=robot.name,
        name=body.name,
        cmp=cmp,
        query_space=body.query_space,
        provenance=Provenance.IMPORTED,
        status=CmpStatus(body.status),
        gains=body.gains,
        e_p=body.e_p,
        mean_error_m=body.mean_error_m,
        fit=fit,
        start_qpos=start_qpos,
    )
    session.commit()
    response.headers["Location"] = f"/api/v1/cmps/{record.id}"
    return cmp_public(record)


@router.get("/{cmp_id}/export", responses=problem_responses(404))
def export_cmp(cmp_id: RowId, session: ReadSessionDep, response: Response) -> CmpExport:
    response.headers["Content-Disposition"] = f'attachment; filename="cmp-{cmp_id}.json"'
    return cmp_export(queries.get_cmp(session, cmp_id=cmp_id))
