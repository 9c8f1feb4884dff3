"""A real browser shows a hammer job of the running service (issue 13): the arm, the hammer
and the table in frame, the strike's paths, the contact-force chart and the impact marked.

`cmpdb serve` and chromium as in tests/e2e/test_viewer_browser.py (its fixture and helpers);
the CMP is the hammer protocol's lift-and-strike on ``coman_arm_hammer``, learned over HTTP.
The screenshot goes to tests/output/viewer_hammer.png; with ``CMPDB_TEST_SCREENSHOTS=1`` it
is also copied to web_viewer/screenshot_hammer.png, the README's figure (not on every run:
each render differs by a few pixels and would change a tracked file).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

import pytest

from server.experiments.hammer import strike_demo
from server.learning.robots import load_robot
from tests.e2e.test_viewer_browser import (  # the browser, the service and what they read
    CHARTS_AND_SCENE_BOX,
    CHROMIUM,
    CHROMIUM_ARGS,
    SCREENSHOT,
    SceneLog,
    Service,
    screenshot_scene,
    service,  # noqa: F401  (the fixture)
    wait_for_job,
    wait_until,
)
from tests.e2e.viewer_pixels import FILL_SHARE, bbox, color_mask, framing
from web_viewer.camera import FILL
from web_viewer.geometry import geom_meshes
from web_viewer.gui import job_line
from web_viewer.paths import BLACK, ORANGE, PURPLE, RED

pytestmark = pytest.mark.browser  # a real chromium: not in make test-fast

ROBOT = "coman_arm_hammer"
SCREENSHOT_HAMMER = SCREENSHOT.with_name("viewer_hammer.png")
README_SCREENSHOT = Path(__file__).resolve().parents[2] / "web_viewer" / "screenshot_hammer.png"
#: Tall enough that viser's panel shows all three charts (e_p, TP, contact force) unscrolled:
#: at 640 px the third one lies below the panel's fold.
VIEWPORT = {"width": 1280, "height": 1160}
#: Learning executions at most: the strike met e_c after 7 and its check when written
#: (succeeded, the learned path black); a job that stops short shows its last one purple,
#: and the test takes either ending.
MAX_ITERATIONS = 8
#: The GUI says no job exists yet, and the 3D canvas has faded in.
WAITING_FOR_A_JOB = f"""() => document.body.innerText.includes({job_line(None)!r})
    && [...document.querySelectorAll("canvas")].every(
        (c) => getComputedStyle(c).opacity === "1")"""
#: The GUI shows the job ([id, status]) with its three charts, and the canvas has faded in
#: (as GUI_SHOWS_JOB in tests/e2e/test_viewer_browser.py).
GUI_SHOWS_HAMMER_JOB = """([jobId, status]) => {
    const text = document.body.innerText;
    const faded = [...document.querySelectorAll("canvas")].every(
        (c) => getComputedStyle(c).opacity === "1");
    return text.includes(`${jobId} · robot`) && text.includes(`· ${status} ·`) && faded
        && document.querySelectorAll(".uplot").length >= 3;
}"""
#: Per uPlot chart: its title, the largest value of its first series, its box and the part
#: of the page its scrolling ancestors (viser's panel) leave visible [px].
CHART_BOXES = """() => [...document.querySelectorAll(".uplot")].map((el) => {
    const chart = Object.values(window.__viserTestpoints?.uplots ?? {}).find(
        ({chart}) => chart.root === el)?.chart;
    let [top, bottom] = [0, window.innerHeight];
    for (let p = el.parentElement; p; p = p.parentElement) {
        if (["auto", "scroll", "hidden"].includes(getComputedStyle(p).overflowY)) {
            const clip = p.getBoundingClientRect();
            [top, bottom] = [Math.max(top, clip.top), Math.min(bottom, clip.bottom)];
        }
    }
    const box = el.getBoundingClientRect();
    return {title: el.querySelector(".u-title")?.innerText ?? "",
        yMax: chart ? Math.max(...chart.data[1]) : null,
        top: box.top, bottom: box.bottom, visibleTop: top, visibleBottom: bottom};
})"""


def strike_cmp_body() -> dict:
    """POST /api/v1/cmps of the hammer protocol's strike (lift 6 cm, strike to the table)."""
    times, positions = strike_demo(load_robot(ROBOT))
    demonstration = {"times": times.tolist(), "positions": positions.tolist()}
    return {"robot": ROBOT, "name": "strike", "query": [0.0], "demonstration": demonstration}


@pytest.mark.slow  # ~20 s: a service, a browser and software WebGL
def test_browser_shows_a_hammer_job_with_its_contact_force(service: Service):  # noqa: F811
    from playwright.sync_api import sync_playwright

    started = time.monotonic()
    api = service.api
    geoms = len(geom_meshes(load_robot(ROBOT).model))  # the arm's, the hammer's, the table's

    scene = SceneLog()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            page = browser.new_page(viewport=VIEWPORT)
            page.on("websocket", lambda ws: ws.on("framereceived", scene.receive))
            # The page is open before the job exists, as for a user who starts one while
            # watching: its camera is aimed for its own canvas when the first frame comes
            # (viser's client once reset it to the initial camera, framed for 1024 x 640).
            page.goto(api.get("/api/v1/health").json()["viewer_url"])
            page.wait_for_function(WAITING_FOR_A_JOB, polling=200, timeout=20_000)
            created = api.post("/api/v1/cmps", json=strike_cmp_body())
            assert created.status_code == 201, created.text
            body = {"type": "learn", "cmp_id": created.json()["id"]}
            job = api.post("/api/v1/jobs", json={**body, "max_iterations": MAX_ITERATIONS})
            assert job.status_code == 202, job.text
            job_id = job.json()["id"]
            wait_until(
                page,
                lambda: len(scene.under(f"/robots/{ROBOT}/", "Mesh")) == geoms,
                30.0,
                "the arm, the hammer and the table in the scene",
            )
            finished = wait_for_job(api, job_id, timeout_s=60.0)
            ending = "/paths/learned" if finished["status"] == "succeeded" else "/paths/last"
            wait_until(
                page,
                lambda: ending in scene.nodes and "/paths/contacts" in scene.nodes,
                10.0,
                f"{ending} and the contact markers",
            )
            nodes = set(scene.under("/paths/"))
            status = [str(job_id), finished["status"]]
            page.wait_for_function(GUI_SHOWS_HAMMER_JOB, arg=status, polling=200, timeout=45_000)
            charts, box = page.evaluate(CHARTS_AND_SCENE_BOX)
            chart_boxes = page.evaluate(CHART_BOXES)
            SCREENSHOT_HAMMER.parent.mkdir(parents=True, exist_ok=True)
            ending_color = BLACK if ending == "/paths/learned" else PURPLE
            rgb = screenshot_scene(  # the robot replays its motion: more tries than a reach
                page, SCREENSHOT_HAMMER, box, blue=False, timeout_s=20.0,
                shows=lambda rgb: (
                    color_mask(rgb, RED, 60).sum() > 30
                    and color_mask(rgb, ending_color, 40).sum() > 100
                    and color_mask(rgb, ORANGE, 60).sum() > 20
                ),
            )  # fmt: skip
        finally:
            browser.close()
    if os.environ.get("CMPDB_TEST_SCREENSHOTS") == "1":
        shutil.copyfile(SCREENSHOT_HAMMER, README_SCREENSHOT)
    print(f"hammer screenshot: {SCREENSHOT_HAMMER}; done after {time.monotonic() - started:.1f} s")

    assert finished["status"] not in ("queued", "running"), finished
    assert finished["iterations_done"] >= 2, finished  # an earlier (grey) path beside it
    # Every finished job shows its last path: black if it converged, else purple.
    assert {"/paths/desired", "/paths/earlier", ending, "/paths/contacts"} <= nodes, nodes
    # The contact-force chart is there, holds a hit and is not clipped by the panel.
    by_label = {chart["labels"][1]: chart for chart in charts}
    assert by_label["|F| [N]"]["points"] > 10 and "e_p [m]" in by_label, by_label
    (contact,) = [c for c in chart_boxes if c["title"].startswith("Contact force")]
    print(f"contact chart: {contact}")
    assert contact["yMax"] > 10.0, contact  # [N]: the face hit the table, not a graze
    assert contact["visibleTop"] <= contact["top"], contact  # not scrolled away, not clipped
    assert contact["bottom"] <= contact["visibleBottom"], contact
    # The impact marker (orange) and the path (red dots, the ending line) are in the picture.
    orange = color_mask(rgb, ORANGE, 60)
    assert orange.sum() > 20, orange.sum()  # a 12 mm marker: tens of pixels or more
    assert color_mask(rgb, RED, 60).sum() > 30  # the desired path's dots
    # Framing, as for the reach: the arm, hammer, table and the whole path in view, filling
    # a sensible share of the visible canvas.
    frame = framing(rgb)
    print(f"framing of {SCREENSHOT_HAMMER.name}: {frame}")
    assert frame["margin_px"] >= 2, frame  # nothing cut off by an edge
    for share in ("width_share", "height_share"):
        assert FILL_SHARE[0] <= frame[share] <= FILL_SHARE[1], frame
    # Framed for this canvas (1280 x 1160), not viser's reset to a 1024 x 640 framing (0.76
    # of the width, cut off on the left): the tight axis spans FILL of the visible canvas
    # (measured 0.69; the geoms lie inside the boxes frame_view fits, the arm moves).
    tight = max(frame["width_share"], frame["height_share"])
    assert abs(tight - FILL) < 0.05, frame
    px0, py0, px1, py1 = frame["paths"]
    cx0, cy0, cx1, cy1 = frame["content"]
    assert cx0 <= px0 and cy0 <= py0 and px1 <= cx1 and py1 <= cy1, frame
    assert py1 - py0 >= 40, frame  # the 11 cm vertical strike is a line, not a speck
    # The impact: where the strike ends, on the table, the lowest point of the vertical
    # path in the picture; the marker's centre lies in the lowest quarter of the path's box.
    ox0, oy0, ox1, oy1 = bbox(orange)
    print(f"impact marker: {(ox0, oy0, ox1, oy1)}")
    assert px0 <= (ox0 + ox1) / 2 <= px1, (frame, bbox(orange))
    assert py1 - (py1 - py0) / 4 <= (oy0 + oy1) / 2 <= py1, (frame, bbox(orange))
