"""Start the live view beside the API (called from the FastAPI lifespan)."""

from __future__ import annotations

import logging

from server.settings import Settings
from web_viewer.app import LiveView
from web_viewer.provider import ViewerProvider

log = logging.getLogger(__name__)


def start_viewer(settings: Settings, provider: ViewerProvider) -> LiveView | None:
    """A started :class:`LiveView` on ``settings.viewer_port``, or None when the port is 0.

    viser moves to the next free port when the configured one is taken: read the real one
    from ``LiveView.get_port()`` / ``.url``. The caller owns it and calls ``stop()``.
    """
    if settings.viewer_port == 0:
        return None
    view = LiveView(provider, host=settings.host, port=settings.viewer_port).start()
    log.info("live view at %s", view.url)
    return view
