"""A real browser shows each registered arm of ../shared with its own meshes (issue 23).

`cmpdb serve` and chromium as in tests/e2e/test_viewer_browser.py (its fixture and helpers).
Each arm is registered over HTTP as a zip of its MJCF and meshes (POST /api/v1/robots), a
14 cm reach of it is learned, and the live view draws it from the model the database holds:
every visible geom of the arm's compiled model arrives as a mesh, and the screenshot shows
the arm and the path in frame. Screenshots go to tests/output/viewer-<arm>.png; with
``CMPDB_TEST_SCREENSHOTS=1`` they are also copied to docs/screenshots/ (the docs' figures).
"""

from __future__ import annotations

import base64
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from server.learning.robots.bundle import ModelBundle
from server.learning.robots.convert import ConversionOptions
from server.learning.robots.registered import define_robot, robot_from_definition
from tests.e2e.test_viewer_browser import (  # the browser, the service and what they read
    CHARTS_AND_SCENE_BOX,
    CHROMIUM,
    CHROMIUM_ARGS,
    GUI_SHOWS_JOB,
    SCREENSHOT,
    SceneLog,
    Service,
    service,  # noqa: F401  (the fixture)
    wait_for_job,
    wait_until,
)
from tests.e2e.viewer_pixels import FILL_SHARE, color_mask, framing, scene_pixels, shows_paths
from tests.robot_models import SHARED_ARMS, shared_arm_path
from tests.utils import demonstration_body
from web_viewer.geometry import geom_meshes
from web_viewer.paths import BLACK, RED

pytestmark = pytest.mark.browser  # a real chromium: not in make test-fast

DOCS = Path(__file__).resolve().parents[2] / "docs" / "screenshots"
#: What GUI_SHOWS_JOB waits for, piece by piece (printed when it times out).
STATE = """() => ({
    text: document.body.innerText.slice(0, 400),
    opacity: [...document.querySelectorAll("canvas")].map((c) => getComputedStyle(c).opacity),
    charts: document.querySelectorAll(".uplot").length,
})"""
REACH_M = (0.0, 0.14, 0.0)
REACH_S = 1.0


def _screenshot(page, path: Path, box) -> np.ndarray:
    """``screenshot_scene`` with a patient renderer: software WebGL drawing an arm of
    ~125,000 mesh faces on a busy machine took over Playwright's 30 s for one frame."""
    deadline = time.monotonic() + 300.0
    while True:
        page.screenshot(path=str(path), timeout=300_000)
        rgb = scene_pixels(path, box)
        if shows_paths(rgb, blue=False) or time.monotonic() > deadline:
            return rgb
        page.wait_for_timeout(500)


@pytest.mark.slow  # minutes: three arms with their meshes, software WebGL
def test_browser_shows_each_registered_arm_with_its_meshes(service: Service):  # noqa: F811
    from playwright.sync_api import sync_playwright

    api = service.api
    arms = {}
    for name, arm in SHARED_ARMS.items():
        bundle = ModelBundle.from_file(shared_arm_path(name))
        body = {
            "name": name,
            "model_zip": base64.b64encode(bundle.to_zip()).decode(),
            "mjcf": bundle.root,
            "ee_body": arm["ee_body"],
            "home_qpos": list(arm["home"]) if "home" in arm else None,
        }
        registered = api.post("/api/v1/robots", json=body, timeout=300.0)
        assert registered.status_code == 201, registered.text
        # what the view must draw: every visible geom of the model it loads from the db
        options = ConversionOptions(ee_body=arm["ee_body"], home_qpos=arm.get("home"))
        robot = robot_from_definition(name, bundle, define_robot(bundle, options, source="mjcf"))
        arms[name] = (registered.json(), len(geom_meshes(robot.model)))
    shots = {}
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            page = browser.new_page(viewport={"width": 1024, "height": 640})
            scene = SceneLog()
            page.on("websocket", lambda ws: ws.on("framereceived", scene.receive))
            page.goto(api.get("/api/v1/health").json()["viewer_url"])
            for name, (robot, geoms) in arms.items():
                demo = demonstration_body(
                    duration_s=REACH_S, offset_m=REACH_M, start_m=robot["home_ee_position"]
                )
                cmp = {"robot": name, "name": "reach", "query": list(REACH_M[:2])}
                created = api.post("/api/v1/cmps", json={**cmp, "demonstration": demo})
                assert created.status_code == 201, created.text
                job = api.post(
                    "/api/v1/jobs", json={"type": "learn", "cmp_id": created.json()["id"]}
                )
                assert job.status_code == 202, job.text
                job_id = job.json()["id"]
                finished = wait_for_job(api, job_id, timeout_s=180.0)
                assert finished["status"] == "succeeded", finished
                wait_until(
                    page,
                    lambda name=name, geoms=geoms: (
                        len(scene.under(f"/robots/{name}/", "Mesh")) == geoms
                        and "/paths/learned" in scene.nodes
                    ),
                    120.0,
                    f"{name}'s {geoms} meshes and its learned path",
                )
                try:
                    page.wait_for_function(
                        GUI_SHOWS_JOB, arg=str(job_id), polling=500, timeout=240_000
                    )
                except Exception:
                    page.screenshot(path=str(SCREENSHOT.with_name(f"viewer-{name}-timeout.png")))
                    print(f"{name}: the page never showed job {job_id}: {page.evaluate(STATE)}")
                    raise
                _, box = page.evaluate(CHARTS_AND_SCENE_BOX)
                path = SCREENSHOT.with_name(f"viewer-{name}.png")
                path.parent.mkdir(parents=True, exist_ok=True)
                time.sleep(1.0)  # the camera's move to the new job settles
                rgb = _screenshot(page, path, box)
                shots[name] = (path, rgb, len(scene.under(f"/robots/{name}/", "Mesh")), geoms)
        finally:
            browser.close()
    if os.environ.get("CMPDB_TEST_SCREENSHOTS") == "1":
        DOCS.mkdir(parents=True, exist_ok=True)
        for name, (path, *_) in shots.items():
            shutil.copyfile(path, DOCS / f"viewer-{name}.png")
    for name, (path, rgb, drawn, geoms) in shots.items():
        frame = framing(rgb)
        print(f"{name}: {drawn} meshes; framing of {path.name}: {frame}")
        assert drawn == geoms >= 8, name  # the arm's own meshes, every visible one
        assert rgb.std() > 10.0  # not a blank canvas
        assert color_mask(rgb, RED, 60).sum() > 30  # the desired path's dots
        assert color_mask(rgb, BLACK, 40).sum() > 100  # the learned path
        assert frame["margin_px"] >= 2, (name, frame)  # nothing cut off by an edge
        for share in ("width_share", "height_share"):
            assert FILL_SHARE[0] <= frame[share] <= FILL_SHARE[1], (name, frame)
        px0, py0, px1, py1 = frame["paths"]
        cx0, cy0, cx1, cy1 = frame["content"]
        assert cx0 <= px0 and cy0 <= py0 and px1 <= cx1 and py1 <= cy1, (name, frame)
        # the path is a line, not a speck (the learned line is 8 px wide). The panda's spans
        # 39-40 px and the others' 53-61 px here, but 28 px once in a fresh-clone run, its far
        # end likely hidden by the arm, which replays the iteration while the shot is taken
        assert max(px1 - px0, py1 - py0) >= 20, (name, frame)
    assert np.all([shot[2] > 0 for shot in shots.values()])
