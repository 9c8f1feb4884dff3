"""One settings object for the service, read from the environment (prefix CMPDB_)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic_settings import BaseSettings, SettingsConfigDict

VAR_DIR = Path("var")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CMPDB_", env_file=".env", extra="ignore")

    #: SQLAlchemy URL. Embedded default: an SQLite file under ./var/. Team mode:
    #: postgresql+psycopg://user@host/dbname
    database_url: str = f"sqlite:///{VAR_DIR / 'cmpdb.sqlite3'}"
    host: str = "127.0.0.1"
    port: int = 8000
    #: Port of the viser live view (viser runs its own server; 0 disables it).
    viewer_port: int = 8080
    #: Largest accepted request body [bytes].
    max_body_bytes: int = 8 * 1024 * 1024
    #: Who runs jobs: "embedded" (worker processes beside the API, the default),
    #: "procrastinate" (team mode: `cmpdb worker` processes on a PostgreSQL queue), or
    #: "none" (jobs stay queued; for tests and read-only replicas).
    job_runner: Literal["embedded", "procrastinate", "none"] = "embedded"
    #: Worker processes of the embedded runner.
    job_workers: int = 2
    #: Level of the service's logs (DEBUG, INFO, WARNING, ERROR), and one JSON object per
    #: line instead of text.
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"] = "INFO"
    log_json: bool = False
    #: Browser origins allowed to call the API from another site (CORS), e.g.
    #: ``["https://lab.example.org"]`` (CMPDB_CORS_ORIGINS, JSON). Empty: none.
    cors_origins: list[str] = []


def redacted_url(url: str) -> str:
    """``url`` with any password replaced by ``***``: what logs, output and errors show."""
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import ArgumentError

    try:
        return make_url(url).render_as_string(hide_password=True)
    except ArgumentError:  # not a URL SQLAlchemy reads: show its scheme only
        return url.split("://", 1)[0] + "://***" if "://" in url else "***"


@lru_cache
def get_settings() -> Settings:
    return Settings()
