"""Live 3D view of learning jobs (viser): robot, scene, Fig. 2 paths, Fig. 3/5 and contact charts.

A thin adapter: it reads :class:`~web_viewer.provider.ViewerProvider` frames and draws them;
it owns no learning logic and no storage.
"""

from server.extras import needs

with needs("viewer", "the live 3D view"):
    from web_viewer.app import LiveView
from web_viewer.provider import InMemoryProvider, IterationFrame, JobSummary, ViewerProvider

__all__ = [
    "InMemoryProvider",
    "IterationFrame",
    "JobSummary",
    "LiveView",
    "ViewerProvider",
]
