"""Health schemas: GET /health (liveness) and GET /ready (readiness), for the routes and
the client alike."""

from __future__ import annotations

from pydantic import BaseModel, Field


class HealthPublic(BaseModel):
    status: str = Field(description='"ok", or "degraded" when the database does not answer')
    version: str
    database: str = Field(description='backend in use: "sqlite" or "postgresql"')
    viewer_url: str | None = Field(
        description="the live view, behind the API's key check (a reader key, or loopback "
        "with no keys); null when it is off"
    )


class CheckPublic(BaseModel):
    ok: bool
    detail: str


class ReadyPublic(BaseModel):
    status: str = Field(description='"ready", or "not ready" when any check fails (503)')
    checks: dict[str, CheckPublic] = Field(description="database, jobs, viewer")
