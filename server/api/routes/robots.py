"""/robots: the robots a client may use (GET), and registering or deleting one (admin).

POST takes the model as a zip of the MJCF and its meshes (base64 in the JSON body, up to
``Settings.max_model_bytes``) or a Menagerie model this service has; the conversion and the
gains by rule run here, in the request (seconds for a model with many meshes), and the
robot is stored with its model's bytes so every worker loads the same model.
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, HTTPException, Response

from db.errors import DuplicateNameError, RecordNotFoundError
from db.vocabulary import RobotSource
from server.api.auth import Admin
from server.api.deps import CatalogDep, DatabaseDep, SessionDep
from server.api.schemas.common import problem_responses
from server.api.schemas.robots import RobotCreate, RobotPublic, RobotsPublic
from server.learning.errors import InvalidInputError, ModelUnavailableError

router = APIRouter(prefix="/robots", tags=["robots"])
log = logging.getLogger(__name__)


@router.get("")
def list_robots(catalog: CatalogDep) -> RobotsPublic:
    """Every robot whose model loads here (one that cannot load is left out and logged)."""
    described = []
    for name in catalog.names():
        try:
            described.append(catalog.describe(name))
        except (ModelUnavailableError, InvalidInputError) as exc:
            log.warning("robot %s left out: %s", name, exc)
    return RobotsPublic(data=described, count=len(described))


@router.get("/{robot}", responses=problem_responses(404, 503))
def read_robot(robot: str, catalog: CatalogDep) -> RobotPublic:
    try:
        return catalog.describe(robot)
    except InvalidInputError:
        raise RecordNotFoundError("robot", robot) from None


@router.post("", status_code=201, responses=problem_responses(409, 413, 422, 503))
def register_robot(
    body: RobotCreate,
    database: DatabaseDep,
    catalog: CatalogDep,
    principal: Admin,
    response: Response,
) -> RobotPublic:
    """Register a robot (admin): convert its model for the 1 kHz eq. 7 loop, derive its
    gains by rule (any given in ``gains`` win), store its model's bytes and hash."""
    # The learning core (MuJoCo) loads with the first registration, not with the app.
    from db.repository.access import record_event
    from server.learning.robots.bundle import ModelBundle
    from server.learning.robots.convert import ConversionOptions
    from server.services import robots as service

    service.check_name(body.name)
    if (body.model_zip is None) == (body.menagerie is None):
        raise InvalidInputError("model_zip", "give exactly one of model_zip and menagerie")
    options = ConversionOptions(
        ee_body=body.ee_body,
        ee_site=body.ee_site,
        base_body=body.base_body,
        home_qpos=None if body.home_qpos is None else tuple(body.home_qpos),
        torque_limit_nm=None if body.torque_limit_nm is None else tuple(body.torque_limit_nm),
    )
    if body.model_zip is not None:
        bundle = ModelBundle.from_zip(body.model_zip, root=body.mjcf)
        source, origin = RobotSource.MJCF, f"upload {bundle.root}"
    else:
        assert body.menagerie is not None
        bundle, origin = service.menagerie_bundle(body.menagerie)
        source = RobotSource.MENAGERIE
    try:
        done = service.register(
            database,
            name=body.name,
            bundle=bundle,
            options=options,
            source=source,
            origin=origin,
            gains=body.gains,
        )
    except DuplicateNameError as exc:
        raise HTTPException(409, str(exc)) from None
    with database.transaction() as session:
        record_event(
            session,
            actor=principal.actor,
            action="robot.register",
            target=f"robot {body.name}",
            model_sha256=done.robot.model_sha256,
            source=source.value,
        )
    response.headers["Location"] = f"/api/v1/robots/{body.name}"
    return catalog.describe(body.name)


@router.delete("/{robot}", status_code=204, responses=problem_responses(404, 409))
def delete_robot(
    robot: str, session: SessionDep, catalog: CatalogDep, principal: Admin
) -> Response:
    """Delete a registered robot (admin); 409 while CMPs or unfinished jobs use it."""
    from db.repository.access import record_event
    from server.services import robots as service

    try:
        service.delete(session, name=robot)
    except (service.RobotInUseError, service.BuiltInRobotError) as exc:
        raise HTTPException(409, str(exc)) from None
    record_event(session, actor=principal.actor, action="robot.delete", target=f"robot {robot}")
    session.commit()
    catalog.forget(robot)
    return Response(status_code=204)
