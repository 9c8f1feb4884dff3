"""server.client against the real service: every operation covered, CMPs, typed errors,
API keys and roles, and the async client."""

from __future__ import annotations

import asyncio
import base64
import inspect

import httpx
import pytest

from db.models import Role
from server.api.main import create_app
from server.api.schemas.access import KeyCreate
from server.api.schemas.cmps import CmpCreate, CmpUpdate
from server.api.schemas.robots import RobotCreate
from server.client import (
    OPERATIONS,
    AsyncCmpdbClient,
    CmpdbClient,
    CmpdbError,
    ConnectionFailed,
    Forbidden,
    Invalid,
    NotFound,
    ServerError,
    StaleVersion,
    Unauthorized,
    Unavailable,
)
from server.settings import Settings
from tests.client.conftest import Service
from tests.robot_models import HOME, tiny_arm_zip
from tests.utils import cmp_create_body, free_port


def _public_methods(cls: type) -> set[str]:
    return {name for name in vars(cls) if not name.startswith("_")}


def test_client_covers_every_operation() -> None:
    app = create_app(Settings(database_url="sqlite://", viewer_port=0, job_runner="none"))
    operations = {
        (method.upper(), path) for path, item in app.openapi()["paths"].items() for method in item
    }
    # one client method per operation: a new route fails here until the client has it
    assert sorted(OPERATIONS.values()) == sorted(operations)
    for name in OPERATIONS:
        sync, aio = getattr(CmpdbClient, name), getattr(AsyncCmpdbClient, name)
        assert inspect.signature(sync).parameters.keys() == inspect.signature(aio).parameters.keys()
    # Besides: waiting for a job, closing, and POST /cmps from recorded files.
    helpers = {"wait", "create_cmp_from_files"}
    assert _public_methods(CmpdbClient) == set(OPERATIONS) | helpers | {"close"}
    assert _public_methods(AsyncCmpdbClient) == set(OPERATIONS) | helpers | {"aclose"}
    for name in helpers:
        sync, aio = getattr(CmpdbClient, name), getattr(AsyncCmpdbClient, name)
        assert inspect.signature(sync).parameters.keys() == inspect.signature(aio).parameters.keys()


def test_cmp_create_list_get_patch_delete(client: CmpdbClient) -> None:
    created = client.create_cmp(CmpCreate.model_validate(cmp_create_body(name="crud")))
    assert (created.status, created.provenance, created.version) == ("untrained", "zero", 1)
    page = client.list_cmps(robot="coman_arm", status="untrained", limit=500)
    assert created.id in {c.id for c in page.data} and page.count >= 1
    assert client.get_cmp(created.id) == created
    renamed = client.update_cmp(created.id, CmpUpdate(name="crud, renamed", version=1))
    assert (renamed.name, renamed.version) == ("crud, renamed", 2)
    with pytest.raises(StaleVersion) as stale:  # based on version 1, which is gone
        client.update_cmp(created.id, {"metadata": {"by": "someone else"}, "version": 1})
    error = stale.value
    assert (error.status, error.title, error.type) == (409, "Conflict", "/problems/stale-version")
    assert error.instance == f"/api/v1/cmps/{created.id}" and "version 2" in error.detail
    with pytest.raises(StaleVersion):
        client.delete_cmp(created.id, version=1)
    assert client.delete_cmp(created.id, version=2) is None
    with pytest.raises(NotFound) as missing:
        client.get_cmp(created.id)
    assert missing.value.status == 404 and missing.value.instance == f"/api/v1/cmps/{created.id}"


def test_export_import_round_trip_trajectory_and_robots(client: CmpdbClient) -> None:
    original = client.create_cmp(cmp_create_body(name="exported", metadata={"lab": "A"}))
    exported = client.export_cmp(original.id)
    imported = client.import_cmp(exported)
    assert imported.id != original.id and imported.provenance == "imported"
    again = client.export_cmp(imported.id)
    # every number bit for bit; only where it came from differs
    assert again.model_dump(exclude={"provenance"}) == exported.model_dump(exclude={"provenance"})
    motion = client.get_trajectory(original.id, dt=0.05)
    assert len(motion.times) == len(motion.positions) == 21  # 1 s demonstration, 50 ms apart
    assert all(len(p) == 3 for p in motion.positions)
    robots = client.list_robots()
    assert "coman_arm" in {r.name for r in robots.data} and robots.count == len(robots.data)
    assert client.get_robot("coman_arm").dof == 4
    with pytest.raises(NotFound):
        client.get_robot("no_such_robot")
    assert client.health().status == "ok"
    assert client.ready().status == "ready"


def test_register_and_delete_a_robot(service: Service, client: CmpdbClient) -> None:
    zipped = base64.b64encode(tiny_arm_zip())  # the schema's field takes base64, as JSON does
    body = RobotCreate(name="client_tiny", model_zip=zipped, ee_site="tool", home_qpos=list(HOME))
    with service.client(Role.WRITER) as writer, pytest.raises(Forbidden):
        writer.register_robot(body)  # registering is for admins
    robot = client.register_robot(body)
    assert (robot.name, robot.dof, robot.source) == ("client_tiny", 4, "mjcf")
    assert client.get_robot("client_tiny").model_sha256 == robot.model_sha256
    with pytest.raises(Invalid) as again:
        client.register_robot(body.model_copy(update={"name": "bad name!"}))
    assert "name" in again.value.detail
    client.delete_robot("client_tiny")
    with pytest.raises(NotFound):
        client.get_robot("client_tiny")
    with pytest.raises(NotFound):
        client.delete_robot("client_tiny")


def test_invalid_names_the_bad_field(client: CmpdbClient) -> None:
    with pytest.raises(Invalid) as body_error:
        client.create_cmp(cmp_create_body(name="bad", n_basis=1))  # the service wants >= 2
    error = body_error.value
    assert (error.status, error.title) == (422, "Unprocessable Content")
    assert error.fields == ["n_basis"] and error.errors[0].location == "body"
    assert error.errors[0].pointer == "/n_basis" and "n_basis" in error.detail
    with pytest.raises(Invalid) as query_error:
        client.list_cmps(limit=0)
    assert query_error.value.fields == ["limit"] and query_error.value.errors[0].location == "query"


def test_keys_and_roles(service: Service, client: CmpdbClient) -> None:
    body = cmp_create_body(name="by role")
    with service.client(role=None) as anonymous:
        assert anonymous.health().status == "ok"  # liveness needs no key
        with pytest.raises(Unauthorized) as no_key:
            anonymous.list_cmps()
    assert no_key.value.status == 401 and "API key" in no_key.value.detail
    mistyped = CmpdbClient(service.base_url, api_key="cmpdb_not-a-key")
    with mistyped, pytest.raises(Unauthorized):
        mistyped.list_cmps()
    with service.client(Role.READER) as reader:
        assert reader.list_cmps().count >= 0
        with pytest.raises(Forbidden) as refused:
            reader.create_cmp(body)
    assert refused.value.status == 403 and "writer" in refused.value.detail
    with service.client(Role.WRITER) as writer:
        cmp_id = writer.create_cmp(body).id
        with pytest.raises(Forbidden):  # deleting is for admins
            writer.delete_cmp(cmp_id)
    created = client.create_key(KeyCreate(name="ci-bot", role="reader"))
    assert created.key.startswith("cmpdb_") and created.role == "reader"
    assert "ci-bot" in {k.name for k in client.list_keys().data}
    with CmpdbClient(service.base_url, api_key=created.key) as bot:
        assert bot.get_cmp(cmp_id).id == cmp_id
        client.revoke_key(created.id)
        with pytest.raises(Unauthorized):
            bot.get_cmp(cmp_id)
    actions = [event.action for event in client.list_audit(limit=10).data]
    assert actions[:2] == ["key.revoke", "key.create"]  # newest first


def test_transport_and_server_errors() -> None:
    nobody = CmpdbClient(f"http://127.0.0.1:{free_port()}", timeout_s=2)
    with nobody, pytest.raises(ConnectionFailed) as refused:
        nobody.health()
    assert isinstance(refused.value.__cause__, httpx.ConnectError) and refused.value.status is None

    def proxy(request: httpx.Request) -> httpx.Response:
        status = 503 if request.url.path.endswith("/cmps") else 502
        return httpx.Response(status, text="<html>bad gateway</html>")

    with CmpdbClient("http://cmpdb.test/api/v1", transport=httpx.MockTransport(proxy)) as client:
        with pytest.raises(Unavailable) as unavailable:
            client.list_cmps()
        with pytest.raises(ServerError) as gateway:
            client.get_cmp(1)
        with pytest.raises(ServerError):  # a 503 that is not the health body: an error
            client.health()
    assert isinstance(unavailable.value, ServerError) and unavailable.value.status == 503
    assert gateway.value.title == "Bad Gateway" and "bad gateway" in gateway.value.detail
    assert not isinstance(gateway.value, Unavailable) and isinstance(gateway.value, CmpdbError)


def test_async_client(service: Service) -> None:
    async def scenario() -> None:
        async with AsyncCmpdbClient(service.base_url, api_key=service.keys[Role.ADMIN]) as aio:
            assert (await aio.health()).status == "ok"
            created = await aio.create_cmp(cmp_create_body(name="async"))
            assert (await aio.get_cmp(created.id)).name == "async"
            await aio.update_cmp(created.id, {"name": "async 2", "version": 1})
            with pytest.raises(StaleVersion):
                await aio.update_cmp(created.id, {"name": "async 3", "version": 1})
            assert created.id in {c.id for c in (await aio.list_cmps(limit=500)).data}
            await aio.delete_cmp(created.id)
            with pytest.raises(NotFound):
                await aio.get_cmp(created.id)
        async with AsyncCmpdbClient(service.base_url) as anonymous:
            with pytest.raises(Unauthorized):
                await anonymous.list_jobs()

    asyncio.run(scenario())
