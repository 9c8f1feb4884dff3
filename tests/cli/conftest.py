"""The CLI against the real service over real HTTP (tests/client's uvicorn thread), on a
throwaway SQLite file, with the embedded job runner and an admin key (keys required)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from click.testing import Result
from typer.testing import CliRunner

from db.models import Role
from server import access
from server.api.main import create_app
from server.cli.app import app
from server.settings import Settings
from tests.client.conftest import serving
from tests.utils import cheap_key_hasher, keyed_database

#: Unset: a key or URL of the environment running the tests must not leak in.
_NO_ENV: dict[str, str | None] = {"CMPDB_URL": None, "CMPDB_API_KEY": None}


def invoke(*args: str, env: dict[str, str | None] | None = None) -> Result:
    return CliRunner().invoke(app, list(args), env={**_NO_ENV, **(env or {})})


@dataclass(frozen=True)
class Remote:
    base_url: str
    database_url: str
    key: str

    def run(self, *args: str, key: str | None = "admin") -> Result:
        """``cmpdb ARGS`` on this service, given its URL and (default) the admin key by the
        environment, as a script would."""
        env = {"CMPDB_URL": self.base_url, "CMPDB_API_KEY": self.key if key == "admin" else key}
        return invoke(*args, env=env)


def failed_cleanly(result: Result) -> bool:
    """Exit status 1 through typer.Exit, with no traceback printed."""
    return (
        result.exit_code == 1
        and isinstance(result.exception, SystemExit)
        and "Traceback" not in result.output
        and "error: Exit" not in result.output  # typer.Exit is no error of its own
    )


@pytest.fixture(scope="package")
def remote(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Remote]:
    url = f"sqlite:///{tmp_path_factory.mktemp('cli') / 'cmpdb.sqlite3'}"
    with pytest.MonkeyPatch.context() as patch:
        # The cheapest argon2 (1 pass, 1 MiB): tests/api/test_auth.py checks the real one.
        cheap = cheap_key_hasher()
        patch.setattr(access, "_HASHER", cheap)
        key = keyed_database(url, [Role.ADMIN])[Role.ADMIN]
        settings = Settings(database_url=url, viewer_port=0, job_runner="embedded", job_workers=1)
        with serving(create_app(settings)) as base_url:
            yield Remote(base_url, url, key)
