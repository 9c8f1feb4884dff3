"""A real browser (Debian chromium) with every request off loopback aborted opens the API
docs: Swagger UI and ReDoc render the service's operations from its own files, and ask
nothing of the internet (a lab network has none).

The service runs in-process under uvicorn on a loopback port (no job runner, no live view).
Skipped without /usr/bin/chromium unless CI=true (.ci/run installs it).
"""

from __future__ import annotations

from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest

from server.api.main import create_app
from server.settings import Settings
from tests.e2e.test_viewer_browser import CHROMIUM, CHROMIUM_ARGS
from tests.utils import serving_in_thread

pytestmark = pytest.mark.browser  # a real chromium: not in make test-fast

LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})
#: What each page shows for POST /api/v1/cmps (operation id cmps-create, tag cmps).
RENDERED = {
    "/api/v1/docs": "#operations-cmps-cmps-create",
    "/api/v1/redoc": '[data-section-id="operation/cmps-create"]',
}


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    url = f"sqlite:///{tmp_path_factory.mktemp('docs') / 'docs.sqlite3'}"
    app = create_app(Settings(database_url=url, viewer_port=0, job_runner="none"))
    with serving_in_thread(app) as base:
        yield base


@pytest.mark.parametrize("page", sorted(RENDERED))
def test_docs_render_with_the_internet_blocked(base_url: str, page: str) -> None:
    from playwright.sync_api import Route, sync_playwright

    blocked: list[str] = []

    def only_loopback(route: Route) -> None:
        if urlsplit(route.request.url).hostname in LOOPBACK:
            route.continue_()
        else:
            blocked.append(route.request.url)
            route.abort("internetdisconnected")

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
        )
        try:
            context = browser.new_context()
            context.route("**/*", only_loopback)
            browser_page = context.new_page()
            browser_page.goto(base_url + page)
            # the operation's element appears once the UI fetched and rendered the schema
            operation = browser_page.wait_for_selector(RENDERED[page], timeout=30_000)
            assert operation is not None and "/api/v1/cmps" in operation.inner_text()
            browser_page.wait_for_load_state("networkidle")
        finally:
            browser.close()
    assert blocked == []  # nothing asked of a CDN, a font service or a validator
