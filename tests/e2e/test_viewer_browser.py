"""A real browser (Debian chromium, software WebGL) opens the live view of the real service.

`cmpdb serve` runs in a subprocess on loopback ports with a throwaway SQLite file and the
embedded job runner; the test posts a CMP and a learn job over HTTP, reads the viewer's URL
from /api/v1/health and watches the job in the viewer. What the scene holds is read from the
websocket frames the browser itself receives (viser's wire format); what it shows, from
screenshots (tests/output/viewer*.png, for a human to look at).

Skipped without /usr/bin/chromium unless CI=true (.ci/run installs it).
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from urllib.parse import urlparse

import httpx
import numpy as np
import pytest

from tests.e2e.viewer_pixels import FILL_SHARE, color_mask, framing, scene_pixels, shows_paths
from tests.utils import cmp_create_body, demonstration_body, free_port
from web_viewer.paths import BLACK, BLUE, PURPLE, RED

pytestmark = pytest.mark.browser  # a real chromium: not in make test-fast

CHROMIUM = Path("/usr/bin/chromium")
SCREENSHOT = Path(__file__).resolve().parents[1] / "output" / "viewer.png"
SCREENSHOT_PICKED = SCREENSHOT.with_name("viewer_iteration0.png")
SCREENSHOT_UNCONVERGED = SCREENSHOT.with_name("viewer_not_converged.png")
# swiftshader gives WebGL without a GPU; the others keep a sandboxless headless run quiet.
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking"]
#: Sideways: coman_arm's forearm lies along +x, so a +x reach would hide inside it.
REACH_M = (0.0, 0.14, 0.0)
REACH_S = 0.75
COMAN_ARM_GEOMS = 8  # visual geoms of coman_arm's MJCF
#: The "Follow live" checkbox: the first visible one (viser's hidden settings have others).
FOLLOW_LIVE = "input[type=checkbox]:visible"

if not CHROMIUM.exists():
    if os.environ.get("CI") == "true":
        pytest.fail(f"{CHROMIUM} is missing: .ci/run installs Debian's chromium", pytrace=False)
    pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)", allow_module_level=True)


@dataclass
class Service:
    api: httpx.Client
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")


@pytest.fixture
def service(tmp_path) -> Iterator[Service]:
    """`cmpdb serve` on 127.0.0.1 with free ports; its whole process group is killed after."""
    api_port, viewer_port = free_port(), free_port()
    cmpdb = Path(sys.executable).with_name("cmpdb")
    command = [str(cmpdb)] if cmpdb.exists() else [sys.executable, "-m", "server.cli.main"]
    command += ["serve", "--host", "127.0.0.1", "--port", str(api_port)]
    command += ["--database-url", f"sqlite:///{tmp_path / 'e2e.sqlite3'}"]
    command += ["--viewer-port", str(viewer_port)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("CMPDB_")}
    env.update(CMPDB_JOB_RUNNER="embedded", CMPDB_JOB_WORKERS="1", PYTHONUNBUFFERED="1")
    log_path = tmp_path / "serve.log"
    with log_path.open("wb") as log_file:
        # own session: the finalizer can end the server and its job workers together
        process = subprocess.Popen(
            command, cwd=tmp_path, env=env, stdout=log_file, stderr=subprocess.STDOUT,
            start_new_session=True,
        )  # fmt: skip
    api = httpx.Client(base_url=f"http://127.0.0.1:{api_port}", timeout=10.0)
    try:
        deadline = time.monotonic() + 30.0
        while True:
            if process.poll() is not None:
                raise AssertionError(f"serve exited {process.returncode}:\n{log_path.read_text()}")
            try:
                if api.get("/api/v1/health").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise AssertionError(f"no health after 30 s:\n{log_path.read_text()}")
            time.sleep(0.1)
        yield Service(api, log_path)
    finally:
        api.close()
        if process.poll() is None:
            process.send_signal(signal.SIGINT)  # uvicorn's graceful stop: closes the runner
            try:
                process.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=5.0)
        with contextlib.suppress(ProcessLookupError):  # job workers left behind by a crash
            os.killpg(process.pid, signal.SIGKILL)


@dataclass
class SceneLog:
    """Scene node names -> the type of the message that created them, from viser's binary
    websocket frames as received.

    A frame: [8 B msgpack size][8 B compressed size][zstd(msgpack)][raw buffers]; the msgpack
    holds {"messages": [{"type": ..., "name": "/scene/path", ...}, ...]}."""

    nodes: dict[str, str] = field(default_factory=dict)
    frames: int = 0

    def receive(self, payload: str | bytes) -> None:
        import msgspec
        import zstandard

        if isinstance(payload, str):
            return
        size, compressed = (int.from_bytes(payload[i : i + 8], "little") for i in (0, 8))
        inner = zstandard.ZstdDecompressor().decompress(
            payload[16 : 16 + compressed], max_output_size=size
        )
        self.frames += 1
        for message in msgspec.msgpack.decode(inner)["messages"]:
            name = message.get("name")
            if not (isinstance(name, str) and name.startswith("/")):
                continue
            if message["type"] == "RemoveSceneNodeMessage":
                self.nodes.pop(name, None)
            elif not message["type"].startswith("Set"):  # Set*: pose/visibility updates
                self.nodes[name] = message["type"]

    def under(self, prefix: str, kind: str = "") -> list[str]:
        return [n for n, t in self.nodes.items() if n.startswith(prefix) and kind in t]


def wait_until(page, condition, timeout_s: float, what: str) -> None:
    """Poll through Playwright (its events, e.g. websocket frames, arrive while it waits)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        page.wait_for_timeout(100)


def wait_for_job(api: httpx.Client, job_id: int, timeout_s: float = 40.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = api.get(f"/api/v1/jobs/{job_id}").json()
        if job["status"] not in ("queued", "running"):
            return job
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} still {job['status']} after {timeout_s} s")


#: The GUI's status line names the job (bold id) as succeeded, both charts are up, and the
#: 3D canvas has faded in: viser holds it at opacity 0.05 until its environment map loads,
#: then fades it to 1 over 5 rendered frames (slow with software WebGL on a busy machine).
GUI_SHOWS_JOB = """(jobId) => {
    const text = document.body.innerText;
    const faded = [...document.querySelectorAll("canvas")].every(
        (c) => getComputedStyle(c).opacity === "1");
    return text.includes(jobId) && text.includes("succeeded") && faded
        && document.querySelectorAll(".uplot").length >= 2;
}"""
#: The status line names the job (``[id, status]``) as ``status``.
GUI_SHOWS_STATUS = """([jobId, status]) => {
    const text = document.body.innerText;
    return text.includes(`${jobId} · robot`) && text.includes(`· ${status} ·`);
}"""
#: Closes viser's "software WebGL" notice (over the scene, with black text); returns the
#: uPlot charts (viser's E2E testpoints: series labels, x scale, points) and the box of the
#: largest canvas, the 3D view (the charts are small canvases).
CHARTS_AND_SCENE_BOX = """() => {
    document.querySelectorAll(".mantine-Notification-closeButton").forEach((b) => b.click());
    const charts = Object.values(window.__viserTestpoints?.uplots ?? {}).map(({chart}) => ({
        labels: chart.series.map((s) => s.label), xMin: chart.scales.x.min,
        xMax: chart.scales.x.max, points: chart.data[0].length}));
    const boxes = [...document.querySelectorAll("canvas")].map((c) => c.getBoundingClientRect());
    const box = boxes.reduce((a, b) => (a.width * a.height >= b.width * b.height ? a : b));
    return [charts, {x: box.x, y: box.y, width: box.width, height: box.height}];
}"""


#: Closes every notice viser shows over the scene (its "software WebGL" one) and returns how
#: many are still in the page: a closed one fades out before it leaves, and the notice can
#: come up after an earlier close (seen once in CI: its box reached the left edge of the
#: screenshot, so the framing check read the robot as cut off).
CLOSE_NOTICES = """() => {
    const buttons = document.querySelectorAll(".mantine-Notification-closeButton");
    buttons.forEach((b) => b.click());
    return buttons.length;
}"""


def screenshot_scene(
    page, path: Path, box, *, blue: bool, timeout_s: float = 8.0, shows=None
) -> np.ndarray:
    """Screenshot until the 3D view shows the paths (with software WebGL on a busy machine a
    frame may take a second), or what ``shows(rgb)`` checks, with no notice over the scene:
    the last scene pixels, checked or not."""
    deadline = time.monotonic() + timeout_s
    while True:
        notices = page.evaluate(CLOSE_NOTICES)
        page.screenshot(path=str(path))
        rgb = scene_pixels(path, box)
        done = shows_paths(rgb, blue=blue) if shows is None else shows(rgb)
        if (done and notices == 0) or time.monotonic() > deadline:
            return rgb
        page.wait_for_timeout(300)


def test_browser_shows_a_job_of_the_running_service(service: Service):
    from playwright.sync_api import sync_playwright

    started = time.monotonic()
    api = service.api
    demo = demonstration_body(duration_s=REACH_S, offset_m=REACH_M)
    created = api.post("/api/v1/cmps", json=cmp_create_body(query=REACH_M[:2], demonstration=demo))
    assert created.status_code == 201, created.text
    job = api.post("/api/v1/jobs", json={"type": "learn", "cmp_id": created.json()["id"]})
    assert job.status_code == 202, job.text
    job_id = job.json()["id"]
    # learns nothing in time: an e_p threshold no execution meets, two executions
    out_of_reach = {"type": "learn", "cmp_id": created.json()["id"], "e_c": 1e-6}
    out_of_reach["max_iterations"] = 2

    viewer_url = api.get("/api/v1/health").json()["viewer_url"]
    assert urlparse(viewer_url).hostname in ("localhost", "127.0.0.1")  # loopback only
    assert viewer_url in api.get("/").text  # the root page links the live view
    assert "/" not in api.get("/api/v1/openapi.json").json()["paths"]  # a page, not the API
    assert f"live view: {viewer_url}" in service.log()  # and `cmpdb serve` printed it

    scene = SceneLog()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            page = browser.new_page(viewport={"width": 1024, "height": 640})
            page.on("websocket", lambda ws: ws.on("framereceived", scene.receive))
            page.goto(viewer_url)
            # Nobody picked a job: the view follows the newest running one by itself.
            wait_until(
                page,
                lambda: (
                    len(scene.under("/robots/coman_arm/", "Mesh")) == COMAN_ARM_GEOMS
                    and scene.under("/paths/", "LineSegments")
                ),
                30.0,
                "the robot and an iteration path in the scene",
            )
            finished = wait_for_job(api, job_id)
            assert finished["status"] == "succeeded", finished  # a 0.75 s reach converges
            # the converging execution is the learned one: drawn thick black
            wait_until(page, lambda: "/paths/learned" in scene.nodes, 10.0, "the learned path")
            assert "/paths/desired" in scene.nodes
            learned_nodes = set(scene.under("/paths/"))
            seen_s = time.monotonic() - started
            # one round trip each: swiftshader starves the renderer, so every call is slow
            page.wait_for_function(GUI_SHOWS_JOB, arg=str(job_id), polling=200, timeout=45_000)
            charts, box = page.evaluate(CHARTS_AND_SCENE_BOX)
            SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
            learned_rgb = screenshot_scene(page, SCREENSHOT, box, blue=False)
            # As a user: type iteration 0 into the slider's box; it turns blue (the learned
            # path stays black) and following live switches off.
            number = page.locator("input.mantine-NumberInput-input").first
            number.fill("0", timeout=30_000)  # a wait: the starved renderer answers late
            number.press("Enter")
            number.blur()
            wait_until(page, lambda: "/paths/current" in scene.nodes, 10.0, "iteration 0 drawn")
            picked_rgb = screenshot_scene(page, SCREENSHOT_PICKED, box, blue=True)
            following = page.locator(FOLLOW_LIVE).first.is_checked()
            # Following live again, the view takes the next job; it stops without converging
            # and shows its last execution, purple.
            page.locator(FOLLOW_LIVE).first.check(timeout=30_000)
            # following again, the view goes back to the newest iteration (the learned one)
            wait_until(page, lambda: "/paths/current" not in scene.nodes, 10.0, "following")
            stopped = api.post("/api/v1/jobs", json=out_of_reach)
            assert stopped.status_code == 202, stopped.text
            stopped_id = stopped.json()["id"]
            unconverged = wait_for_job(api, stopped_id)
            wait_until(page, lambda: "/paths/last" in scene.nodes, 10.0, "the last path")
            status = [str(stopped_id), unconverged["status"]]
            page.wait_for_function(GUI_SHOWS_STATUS, arg=status, polling=200, timeout=10_000)
            stopped_nodes = set(scene.under("/paths/"))
            stopped_rgb = screenshot_scene(
                page, SCREENSHOT_UNCONVERGED, box, blue=False,
                shows=lambda rgb: color_mask(rgb, PURPLE, 60).sum() > 100,
            )  # fmt: skip
        finally:
            browser.close()
    elapsed_s = time.monotonic() - started
    print(f"viewer screenshots: {SCREENSHOT} {SCREENSHOT_PICKED} {SCREENSHOT_UNCONVERGED}")
    print(f"scene complete after {seen_s:.1f} s, browser part done after {elapsed_s:.1f} s")

    assert following is False
    assert finished["iterations_done"] >= 2  # an earlier (grey) path beside the learned one
    assert {"/paths/desired", "/paths/earlier", "/paths/learned"} <= learned_nodes
    assert "/paths/current" not in learned_nodes  # the learned execution is drawn once, black
    by_label = {chart["labels"][1]: chart for chart in charts}
    e_p_chart, tp_chart = by_label["e_p [m]"], by_label["joint 1 [N m]"]  # Fig. 5, Fig. 3
    assert e_p_chart["points"] == finished["iterations_done"]  # one e_p per execution
    assert (e_p_chart["xMin"], e_p_chart["xMax"]) == (0, finished["iterations_done"] - 1)
    assert tp_chart["points"] > 10 and tp_chart["xMax"] > tp_chart["xMin"]  # a drawn curve
    assert len(tp_chart["labels"]) == 1 + 4  # t and coman_arm's 4 joints
    for rgb in (learned_rgb, picked_rgb):
        assert rgb.std() > 10.0  # a blank/one-colour canvas has std ~0
        assert color_mask(rgb, RED, 60).sum() > 30  # desired path dots
    assert color_mask(learned_rgb, BLACK, 40).sum() > 100  # learned path, 8 px wide
    # picked: iteration 0 on top (5 px blue), the learned path thin (2.5 px) behind it
    assert color_mask(picked_rgb, BLUE, 60).sum() > 50
    assert color_mask(picked_rgb, BLACK, 40).sum() > 10

    # Framing (issue 13): where the camera starts, the robot and the whole path are in view
    # (no edge touched) and fill a sensible share of what the panel leaves visible.
    frame = framing(learned_rgb)
    print(f"framing of {SCREENSHOT.name}: {frame}")
    assert frame["margin_px"] >= 2, frame  # nothing cut off by an edge
    for share in ("width_share", "height_share"):
        assert FILL_SHARE[0] <= frame[share] <= FILL_SHARE[1], frame
    px0, py0, px1, py1 = frame["paths"]
    cx0, cy0, cx1, cy1 = frame["content"]
    assert cx0 <= px0 and cy0 <= py0 and px1 <= cx1 and py1 <= cy1, frame
    assert max(px1 - px0, py1 - py0) >= 40, frame  # the 14 cm path is a line, not a speck
    # A job stopped without converging: its last execution drawn (purple), nothing learned.
    assert unconverged["status"] not in ("queued", "running", "succeeded"), unconverged
    assert unconverged["iterations_done"] >= 1, unconverged
    assert "/paths/last" in stopped_nodes and "/paths/learned" not in stopped_nodes
    assert color_mask(stopped_rgb, PURPLE, 60).sum() > 100  # the last path, 8 px wide
    assert color_mask(stopped_rgb, RED, 60).sum() > 30  # beside the desired path
