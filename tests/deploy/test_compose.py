"""docker/compose.yaml agrees with Settings (server/settings.py) and the CLI (server/cli/).

No container engine runs here, so the file is read as compose reads it and every service's
command, environment, ports, health check and URLs are checked against the code; `docker
compose config` also runs where the compose plugin is installed.
"""

from __future__ import annotations

import copy
import os
import shutil
import subprocess

import pytest
import typer.main

from server.api.routes import health
from server.cli.app import app
from server.settings import Settings
from tests.deploy.compose_check import (
    COMPOSE_PATH,
    ROOT,
    api_paths,
    environment,
    load_compose,
    parse_command,
)
from tests.deploy.compose_check import compose_problems as _compose_problems

#: What `docker compose` would read from the shell in docs/deployment.md's steps.
SHELL_ENV = {"CMPDB_ADMIN_KEY": "test-admin-key", "POSTGRES_PASSWORD": "pg-test-password"}
HEALTH_PATHS = api_paths(health.router)
CLI = typer.main.get_command(app)


def compose_problems(compose: dict) -> list[str]:
    return _compose_problems(compose, settings=Settings, cli=CLI, health_paths=HEALTH_PATHS)


@pytest.fixture(scope="module")
def compose() -> dict:
    return load_compose(COMPOSE_PATH, SHELL_ENV)


def services_running(compose: dict, *command: str) -> list[str]:
    """Names of the services whose command is ``cmpdb <command> ...``."""
    found = []
    for name, service in compose["services"].items():
        argv = service.get("command")
        if isinstance(argv, list) and argv[:1] == ["cmpdb"]:
            try:
                path, _ = parse_command(argv[1:], CLI)
            except ValueError:
                continue
            if path == command:
                found.append(name)
    return found


def test_compose_agrees_with_settings_and_cli(compose: dict) -> None:
    assert compose_problems(compose) == []


def test_team_mode_has_each_role(compose: dict) -> None:
    services = compose["services"]
    assert len(services_running(compose, "serve")) == 1
    assert services_running(compose, "worker") == ["worker"]
    assert len(services_running(compose, "viewer")) == 1
    (postgres,) = [s for s in services.values() if str(s.get("image", "")).startswith("postgres")]
    # The database outlives its container: a named volume at the image's data directory.
    volume, _, target = postgres["volumes"][0].partition(":")
    assert target == "/var/lib/postgresql/data" and volume in compose["volumes"]
    assert "ports" not in postgres  # reached only over the compose network


def test_api_key_comes_from_a_secret_or_the_environment(compose: dict) -> None:
    (api,) = services_running(compose, "serve")
    env = environment(compose["services"][api])
    secret = env["CMPDB_ADMIN_KEY_FILE"].removeprefix("/run/secrets/")
    assert "environment" in compose["secrets"][secret] or "file" in compose["secrets"][secret]
    assert "CMPDB_ADMIN_KEY" not in env  # a file, so `docker inspect` does not show the key


# Each drift the check must catch: (where, edit of the parsed compose file, expected words).
def _add_env(service: str, key: str, value: str):
    return lambda c: c["services"][service]["environment"].__setitem__(key, value)


DRIFTS = {
    "unknown setting": (_add_env("worker", "CMPDB_NO_SUCH_SETTING", "1"), "not a setting"),
    "bad setting value": (_add_env("api", "CMPDB_JOB_RUNNER", "celery"), "CMPDB_JOB_RUNNER"),
    "embedded runner": (_add_env("api", "CMPDB_JOB_RUNNER", "embedded"), "procrastinate"),
    "unknown option": (
        lambda c: c["services"]["worker"]["command"].append("--no-such-option"),
        "No such option",
    ),
    "unknown command": (
        lambda c: c["services"]["worker"].__setitem__("command", ["cmpdb", "no-such-command"]),
        "no command 'no-such-command'",
    ),
    "published port": (
        lambda c: c["services"]["api"].__setitem__("ports", ["8000:9000"]),
        "listens on 8000",
    ),
    "viewer url": (_add_env("api", "CMPDB_VIEWER_UPSTREAM", "http://viewer:9999"), "9999"),
    "database url": (
        _add_env("worker", "CMPDB_DATABASE_URL", "postgresql+psycopg://cmpdb:x@postgres/other"),
        "differ from postgres",
    ),
    "missing secret": (lambda c: c["services"]["api"].pop("secrets"), "not given"),
    "unscalable worker": (
        lambda c: c["services"]["worker"].__setitem__("container_name", "w"),
        "--scale worker",
    ),
    "no admin key": (
        lambda c: c["services"]["api"]["environment"].pop("CMPDB_ADMIN_KEY_FILE"),
        "without an admin key",
    ),
}


@pytest.mark.parametrize("drift", sorted(DRIFTS))
def test_check_catches_drift(compose: dict, drift: str) -> None:
    edit, expected = DRIFTS[drift]
    drifted = copy.deepcopy(compose)
    edit(drifted)
    problems = compose_problems(drifted)
    assert any(expected in problem for problem in problems), problems


def _compose_plugin() -> str | None:
    """Why `docker compose` cannot run here, or None when it can."""
    docker = shutil.which("docker")
    if docker is None:
        return "no docker CLI on PATH"
    try:
        version = subprocess.run(
            [docker, "compose", "version"], capture_output=True, text=True, timeout=20
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"`docker compose version` failed: {exc}"
    if version.returncode != 0:
        first = (version.stderr.strip().splitlines() or ["no output"])[0]
        return f"the docker compose plugin is not installed ({docker}: {first})"
    return None


def test_docker_compose_config(compose: dict) -> None:
    reason = _compose_plugin()
    if reason is not None:
        pytest.skip(reason)
    result = subprocess.run(
        ["docker", "compose", "-f", str(COMPOSE_PATH), "config", "--services"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env={"PATH": os.environ["PATH"], "HOME": os.environ.get("HOME", "/"), **SHELL_ENV},
    )
    assert result.returncode == 0, result.stderr
    assert set(result.stdout.split()) == set(compose["services"])
