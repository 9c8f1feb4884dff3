"""The FastAPI application factory."""

from __future__ import annotations

from fastapi import FastAPI

from server import __version__
from server.api.routes import health
from server.settings import Settings, get_settings


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(
        title="cmpdb",
        version=__version__,
        summary="Learn, store and generalize Compliant Movement Primitives.",
        openapi_url="/api/v1/openapi.json",
        docs_url="/api/v1/docs",
    )
    app.state.settings = settings
    app.include_router(health.router, prefix="/api/v1")
    return app
