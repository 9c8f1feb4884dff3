from __future__ import annotations

from fastapi import APIRouter, Request
from pydantic import BaseModel

from server import __version__

router = APIRouter(tags=["health"])


class HealthPublic(BaseModel):
    status: str
    version: str
    database: str
    viewer_url: str | None


@router.get("/health")
def health(request: Request) -> HealthPublic:
    settings = request.app.state.settings
    backend = settings.database_url.split(":", 1)[0].split("+", 1)[0]
    viewer_url = getattr(request.app.state, "viewer_url", None)
    return HealthPublic(status="ok", version=__version__, database=backend, viewer_url=viewer_url)
