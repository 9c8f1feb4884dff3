"""A real browser opens the live view through the API's proxy with a reader key (issue 12).

`cmpdb serve` as in test_viewer_browser.py, on a database that already holds keys, so every
request needs one. The browser is refused without a key (page 401, websocket 4401), then
follows a link with ``?key=`` from another site (http://localhost vs http://127.0.0.1: two
sites), lands on /viewer/ without the key in its address, and watches a job drawn over the
proxied websocket. A page of another site cannot open that websocket (4403).
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from urllib.parse import urlsplit

import httpx
import pytest
import viser

from db.engine import Database
from db.migrate import upgrade
from db.models import Role
from server.access import create_key
from tests.e2e.test_viewer_browser import (  # the browser, the service and what they read
    CHARTS_AND_SCENE_BOX,
    CHROMIUM,
    CHROMIUM_ARGS,
    COMAN_ARM_GEOMS,
    GUI_SHOWS_JOB,
    REACH_M,
    REACH_S,
    SCREENSHOT,
    SceneLog,
    Service,
    screenshot_scene,
    service,  # noqa: F401  (the fixture, started by keyed_service)
    shows_paths,
    wait_for_job,
    wait_until,
)
from tests.utils import cmp_create_body, demonstration_body

pytestmark = pytest.mark.browser  # a real chromium: not in make test-fast

SCREENSHOT_PROXIED = SCREENSHOT.with_name("viewer_proxied.png")
#: The close code a websocket opened by the page gets (or "message" if it was let in).
SOCKET_CLOSE_CODE = """([url, protocol]) => new Promise((resolve) => {
    const socket = new WebSocket(url, [protocol]);
    socket.onmessage = () => { resolve("message"); socket.close(); };
    socket.onclose = (event) => resolve(event.code);
})"""
ADD_LINK = """(href) => {
    const link = Object.assign(document.createElement("a"), {id: "open", href, textContent: "go"});
    document.body.append(link);
}"""


@pytest.fixture
def keyed_service(tmp_path, request) -> Iterator[tuple[Service, dict[Role, str]]]:
    """The service on a database holding a reader and a writer key (made before it starts)."""
    database = Database.connect(f"sqlite:///{tmp_path / 'e2e.sqlite3'}")  # `service`'s file
    try:
        upgrade(database.engine)
        with database.transaction() as session:
            keys = {
                role: create_key(session, name=role.value, role=role, actor="test")[0]
                for role in (Role.READER, Role.WRITER)
            }
    finally:
        database.close()
    yield request.getfixturevalue("service"), keys


def test_browser_opens_the_view_through_the_proxy_with_a_reader_key(keyed_service):
    from playwright.sync_api import sync_playwright

    started = time.monotonic()
    served, keys = keyed_service
    api = served.api
    api.headers["Authorization"] = f"Bearer {keys[Role.WRITER]}"
    demo = demonstration_body(duration_s=REACH_S, offset_m=REACH_M)
    created = api.post("/api/v1/cmps", json=cmp_create_body(query=REACH_M[:2], demonstration=demo))
    assert created.status_code == 201, created.text
    job = api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": created.json()["id"]})
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]

    viewer_url = api.get("/api/v1/health").json()["viewer_url"]
    port = urlsplit(viewer_url).port
    assert viewer_url == f"http://127.0.0.1:{port}/viewer/"  # the API's port: proxied
    assert f"live view: {viewer_url}" in served.log()
    refused = httpx.get(viewer_url, timeout=10.0)
    assert refused.status_code == 401
    assert refused.headers["content-type"] == "application/problem+json"
    socket_url = f"ws://127.0.0.1:{port}/viewer"  # what viser's client opens from /viewer/
    protocol = f"viser-v{viser.__version__}"

    scene, sockets = SceneLog(), []

    def on_socket(socket) -> None:
        sockets.append(socket.url)
        socket.on("framereceived", scene.receive)

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            context = browser.new_context(viewport={"width": 1024, "height": 640})
            page = context.new_page()
            # Without a key: the page, and a websocket from a page of the API's own origin.
            response = page.goto(viewer_url)
            assert response is not None and response.status == 401
            no_key_code = page.evaluate(SOCKET_CLOSE_CODE, [socket_url, protocol])
            # With a key, as a person would: a link on a page of another site.
            page.goto(f"http://localhost:{port}/")
            page.evaluate(ADD_LINK, f"{viewer_url}?key={keys[Role.READER]}")
            page.on("websocket", on_socket)
            page.click("#open")
            wait_until(
                page,
                lambda: (
                    len(scene.under("/robots/coman_arm/", "Mesh")) == COMAN_ARM_GEOMS
                    and scene.under("/paths/", "LineSegments")
                ),
                30.0,
                "the robot and an iteration path in the scene",
            )
            landed_url = page.url
            cookies = {c["name"]: c for c in context.cookies()}
            finished = wait_for_job(api, job_id)
            wait_until(page, lambda: "/paths/learned" in scene.nodes, 10.0, "the learned path")
            page.wait_for_function(
                GUI_SHOWS_JOB, arg=str(job_id), polling=200, timeout=45_000
            )  # the status line after the job ends: slow on a loaded 2-core host (20 s missed once)
            _, box = page.evaluate(CHARTS_AND_SCENE_BOX)
            SCREENSHOT_PROXIED.parent.mkdir(parents=True, exist_ok=True)
            rgb = screenshot_scene(page, SCREENSHOT_PROXIED, box, blue=False)
            # A page of another site, in the same browser (the cookie is there), is refused.
            other_site = context.new_page()
            other_site.goto(f"http://localhost:{port}/")
            cross_site_code = other_site.evaluate(SOCKET_CLOSE_CODE, [socket_url, protocol])
        finally:
            browser.close()
    elapsed_s = time.monotonic() - started
    print(f"proxied viewer screenshot: {SCREENSHOT_PROXIED}; done after {elapsed_s:.1f} s")

    assert no_key_code == 4401  # refused before anything was relayed
    assert cross_site_code == 4403  # its Origin is not the API's host
    assert urlsplit(landed_url).path == "/viewer/" and "key=" not in landed_url
    assert sockets and all(url == socket_url for url in sockets)  # through the API's port
    cookie = cookies["cmpdb_key"]
    assert cookie["value"] == keys[Role.READER]
    assert (cookie["httpOnly"], cookie["sameSite"], cookie["path"]) == (True, "Strict", "/")
    assert finished["status"] == "succeeded", finished
    assert {"/paths/desired", "/paths/learned"} <= set(scene.nodes)
    assert shows_paths(rgb, blue=False)  # red desired dots, the black learned path
