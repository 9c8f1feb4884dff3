"""API keys and the audit log (admin only)."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, Field

from db.vocabulary import RoleName
from server.api.schemas.common import STRICT_INPUT


class KeyCreate(BaseModel):
    model_config = STRICT_INPUT

    name: str = Field(
        min_length=1,
        max_length=100,
        pattern=r"^[A-Za-z0-9._@-]+$",
        description="Unique; letters, digits and . _ @ - (who holds the key, e.g. 'ci-bot').",
    )
    role: RoleName


class KeyPublic(BaseModel):
    id: int
    name: str
    role: RoleName
    created_at: datetime
    created_by: str
    revoked_at: datetime | None


class KeyCreated(KeyPublic):
    key: str = Field(description="The key itself. It is shown this once and never stored.")


class KeysPublic(BaseModel):
    data: list[KeyPublic]
    count: int


class AuditEventPublic(BaseModel):
    id: int
    at: datetime
    actor: str = Field(description='"key:<name>", "local" (open loopback mode) or "cli:<user>"')
    action: str = Field(description='"key.create", "key.revoke" or "cmp.delete"')
    target: str
    detail: dict[str, Any]


class AuditEventsPublic(BaseModel):
    data: list[AuditEventPublic]
    count: int
