"""One settings object for the service, read from the environment (prefix CMPDB_)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict

# redacted_url is imported from here by the CLI (and the tests): its home is the leaf module
from server.database_url import redacted_url as redacted_url

VAR_DIR = Path("var")


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="CMPDB_", env_file=".env", extra="ignore")

    #: SQLAlchemy URL. Embedded default: an SQLite file under ./var/. Team mode:
    #: postgresql+psycopg://user@host/dbname
    database_url: str = f"sqlite:///{VAR_DIR / 'cmpdb.sqlite3'}"
    host: str = "127.0.0.1"
    port: int = 8000
    #: Port of the viser live view, a child process on 127.0.0.1 only: browsers open it
    #: through the API at /viewer/, behind the key check (0 disables it). Also the port of
    #: `cmpdb viewer` when it is given no --port.
    viewer_port: int = 8080
    #: URL of a live view run as its own process (`cmpdb viewer`), e.g. http://viewer:8080
    #: in docker compose: the API then starts no viewer child and proxies /viewer/ to it.
    viewer_upstream: str | None = None
    #: Largest accepted request body [bytes].
    max_body_bytes: int = 8 * 1024 * 1024
    #: Largest body of POST /api/v1/robots [bytes]: a robot's zip, base64 (4/3 of it).
    max_model_bytes: int = 96 * 1024 * 1024
    #: Who runs jobs: "embedded" (worker processes beside the API, the default),
    #: "procrastinate" (team mode: `cmpdb worker` processes on a PostgreSQL queue), or
    #: "none" (jobs stay queued; for tests and read-only replicas).
    job_runner: Literal["embedded", "procrastinate", "none"] = "embedded"
    #: Worker processes of the embedded runner.
    job_workers: int = 2
    #: A hardware job whose robot client sent nothing for this long is interrupted [s].
    hardware_timeout_s: float = Field(default=60.0, gt=0, le=86_400)
    #: CPU niceness added to the processes that run jobs, embedded workers and `cmpdb worker`
    #: alike (0-19; 0: the API's priority).
    #: Learning is throughput work beside a latency-bound API on the same cores: with 10, a
    #: busy API takes the CPU first and jobs use what is left.
    job_nice: int = Field(default=10, ge=0, le=19)
    #: Level of the service's logs (DEBUG, INFO, WARNING, ERROR), and one JSON object per
    #: line instead of text.
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"] = "INFO"
    log_json: bool = False
    #: Browser origins allowed to call the API from another site (CORS), e.g.
    #: ``["https://lab.example.org"]`` (CMPDB_CORS_ORIGINS, JSON). Empty: none.
    cors_origins: list[str] = []
    #: An admin API key the service stores (hashed) at start, so that a fresh deployment
    #: has one: given directly (CMPDB_ADMIN_KEY) or as a file, e.g. a Docker secret
    #: (CMPDB_ADMIN_KEY_FILE=/run/secrets/cmpdb_admin_key). More keys: `cmpdb keys create`.
    admin_key: SecretStr | None = None
    admin_key_file: Path | None = None

    def bootstrap_admin_key(self) -> str | None:
        """The admin key of the settings, if any (the file's content, stripped)."""
        if self.admin_key is not None:
            return self.admin_key.get_secret_value().strip() or None
        if self.admin_key_file is not None:
            try:
                return self.admin_key_file.read_text().strip() or None
            except OSError as exc:
                raise ValueError(
                    f"CMPDB_ADMIN_KEY_FILE {self.admin_key_file}: cannot read it ({exc})"
                ) from None
        return None


@lru_cache
def get_settings() -> Settings:
    return Settings()
