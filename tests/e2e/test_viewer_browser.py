"""A real browser (Debian chromium, software WebGL) opens the live view of a real learning job.

Skipped without /usr/bin/chromium unless CI=true (.ci/run installs it). The screenshot is
written to tests/output/viewer.png for a human to look at.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pytest

from tests.utils import free_port, learn_into_provider
from web_viewer import InMemoryProvider, LiveView
from web_viewer.paths import BLACK, BLUE, RED

CHROMIUM = Path("/usr/bin/chromium")
SCREENSHOT = Path(__file__).resolve().parents[1] / "output" / "viewer.png"
SCREENSHOT_PICKED = SCREENSHOT.with_name("viewer_iteration0.png")
# swiftshader gives WebGL without a GPU; the others keep a sandboxless headless run quiet.
CHROMIUM_ARGS = ["--no-sandbox", "--enable-unsafe-swiftshader", "--disable-background-networking"]

if not CHROMIUM.exists():
    if os.environ.get("CI") == "true":
        pytest.fail(f"{CHROMIUM} is missing: .ci/run installs Debian's chromium", pytrace=False)
    pytest.skip(f"{CHROMIUM} not installed (apt-get install -y chromium)", allow_module_level=True)


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
        time.sleep(0.05)


def scene_box(page) -> dict[str, float]:
    """Bounding box of the largest canvas: the 3D view (the charts are small canvases)."""
    boxes = [c.bounding_box() for c in page.locator("canvas").all()]
    return max((b for b in boxes if b is not None), key=lambda b: b["width"] * b["height"])


def scene_pixels(screenshot: Path, box: dict[str, float]) -> np.ndarray:
    """RGB of the 3D canvas in ``screenshot``, minus the GUI panel over its right side and the
    axes gizmo (red, green, blue) in its bottom-left corner. Shape (h, w, 3) uint8."""
    from matplotlib.image import imread

    rgb = (imread(screenshot)[..., :3] * 255).astype(np.uint8)
    x0, y0 = int(box["x"]), int(box["y"])
    return rgb[y0 : y0 + int(box["height"] * 0.85), x0 : x0 + int(box["width"] * 0.6)]


def color_mask(rgb: np.ndarray, color: tuple[int, int, int], tolerance: int) -> np.ndarray:
    return np.all(np.abs(rgb.astype(int) - np.array(color)) <= tolerance, axis=-1)


def test_browser_shows_robot_and_paths_of_a_learning_job():
    from playwright.sync_api import sync_playwright

    provider = InMemoryProvider()
    with LiveView(provider, port=free_port()) as view:
        result = learn_into_provider(provider, "job-e2e", iterations=6)
        assert len(result.trace) >= 2  # at least one earlier (grey) path beside the current one
        wait_for(lambda: view.redraws >= 1 and view.playback is not None, 10.0, "a first draw")
        wait_for(
            lambda: view.controls.iteration.value == result.trace[-1].index, 5.0, "follow live"
        )
        # Scene side: the robot's geoms and the Fig. 2 paths exist as viser nodes.
        assert len(view.robots["coman_arm"].geom_handles) == 8  # coman_arm's 8 visual geoms
        assert view.paths is not None
        assert view.paths.drawn == {"desired", "earlier", "learned"}  # current is the learned

        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(
                executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
            )
            try:
                page = browser.new_page(viewport={"width": 1024, "height": 640})
                page.goto(view.url)
                # viser registers a client after its first camera message: the page is live.
                wait_for(lambda: len(view.server.get_clients()) >= 1, 20.0, "a websocket client")
                page.wait_for_selector("canvas", timeout=20_000)
                page.wait_for_selector(".uplot", timeout=20_000)
                charts = page.locator(".uplot").count()
                box = scene_box(page)
                poses_before = view.pose_updates
                page.wait_for_timeout(1000)  # let swiftshader draw a few frames of the replay
                SCREENSHOT.parent.mkdir(parents=True, exist_ok=True)
                page.screenshot(path=str(SCREENSHOT))
                learned_rgb = scene_pixels(SCREENSHOT, box)
                # As a user: type iteration 0 into the slider's box; the learned path stays
                # black, iteration 0 (the one farthest from it, so not hidden under it) turns
                # blue, following live switches off.
                number = page.locator("input.mantine-NumberInput-input").first
                number.fill("0", timeout=5_000)
                number.press("Enter")
                number.blur()
                wait_for(lambda: view.controls.iteration.value == 0, 10.0, "iteration 0 picked")
                wait_for(lambda: "current" in view.paths.drawn, 5.0, "iteration 0 drawn")
                page.wait_for_timeout(1000)
                page.screenshot(path=str(SCREENSHOT_PICKED))
                picked_rgb = scene_pixels(SCREENSHOT_PICKED, box)
            finally:
                browser.close()
        assert view.pose_updates > poses_before  # the replay kept moving the robot
        assert view.controls.follow.value is False
    print(f"viewer screenshots: {SCREENSHOT} {SCREENSHOT_PICKED}")

    assert charts >= 2  # e_p (Fig. 5) and the TP per joint (Fig. 3)
    for scene in (learned_rgb, picked_rgb):
        assert scene.std() > 10.0  # a blank/one-colour canvas has std ~0
        assert color_mask(scene, RED, 60).sum() > 30  # desired path dots
        assert color_mask(scene, BLACK, 40).sum() > 100  # learned path, 8 px wide
    assert color_mask(picked_rgb, BLUE, 60).sum() > 50  # iteration 0, 4 px wide, partly hidden
