from __future__ import annotations

from fastapi import APIRouter, Request, Response
from pydantic import BaseModel, Field
from sqlalchemy import text

from server import __version__

router = APIRouter(tags=["health"])


class HealthPublic(BaseModel):
    status: str = Field(description='"ok", or "degraded" when the database does not answer')
    version: str
    database: str = Field(description='backend in use: "sqlite" or "postgresql"')
    viewer_url: str | None


@router.get("/health")
def health(request: Request, response: Response) -> HealthPublic:
    settings = request.app.state.settings
    backend = settings.database_url.split(":", 1)[0].split("+", 1)[0]
    viewer_url = getattr(request.app.state, "viewer_url", None)
    status = "ok"
    database = getattr(request.app.state, "db", None)
    if database is not None:
        try:
            with database.engine.connect() as connection:
                connection.execute(text("SELECT 1"))
        except Exception:  # any driver error means the same to a client: no database
            status = "degraded"
            response.status_code = 503
    return HealthPublic(status=status, version=__version__, database=backend, viewer_url=viewer_url)
