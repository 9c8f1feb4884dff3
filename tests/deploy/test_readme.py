"""The "Team deployment" commands of docs/deployment.md name services, commands and routes that
exist."""

from __future__ import annotations

import re
import shlex

import pytest
import typer.main

from server.api.routes import cmps, health
from server.cli.app import app
from tests.deploy.compose_check import (
    COMPOSE_PATH,
    ROOT,
    api_paths,
    load_compose,
    parse_command,
)

#: The page that holds the team-deployment steps (the README links to it).
DEPLOYMENT = "docs/deployment.md"
CLI = typer.main.get_command(app)
ROUTES = api_paths(health.router, cmps.router)


@pytest.fixture(scope="module")
def section() -> str:
    text = (ROOT / DEPLOYMENT).read_text()
    match = re.search(r"^## Team deployment\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert match, f"{DEPLOYMENT} has no '## Team deployment' section"
    return match.group(1)


def shell_lines(section: str) -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", section, re.S)
    joined = re.sub(r"\\\n\s*", " ", "".join(blocks))
    return [line.strip() for line in joined.splitlines() if line.strip()[:1] not in ("", "#")]


def test_cmpdb_commands_exist(section: str) -> None:
    # In shell blocks and in inline `code`; `cmpdb:latest` and paths are not commands.
    candidates = [*shell_lines(section), *re.findall(r"`(cmpdb [^`]+)`", section)]
    invocations = [
        shlex.split(m)
        for line in candidates
        for m in re.findall(r"(?<![\w/.:-])cmpdb((?: +[^\s|)\"';&`]+)+)", line)
    ]
    assert any(argv[:2] == ["keys", "create"] for argv in invocations), invocations
    for argv in invocations:
        parse_command(argv, CLI)  # raises CommandError naming what the CLI lacks


def test_compose_services_and_routes_exist(section: str) -> None:
    compose = load_compose(COMPOSE_PATH, {})
    lines = shell_lines(section)
    files = re.findall(r"docker compose -f (\S+)", " ".join(lines))
    assert files and {ROOT / f for f in files} == {COMPOSE_PATH}
    named = re.findall(r"(?:exec (?:-T )?|--scale )(\w+)", " ".join(lines))
    assert named and set(named) <= set(compose["services"]), named
    urls = re.findall(r"http://localhost:(\d+)(/\S*)", " ".join(lines))
    (api,) = [s for s in compose["services"].values() if s.get("ports")]
    published = {p.split(":")[-2] for p in api["ports"]}
    for port, path in urls:
        assert port in published and path in ROUTES, (port, path)
