"""docker/Dockerfile and constraints.txt: a slim, non-root, locked image with its models."""

from __future__ import annotations

import fnmatch
import re
import tomllib

import pytest
from packaging.utils import canonicalize_name

from server.api.routes import health
from server.learning.robots.iiwa14 import MENAGERIE_ROBOT
from server.settings import Settings
from tests.deploy.compose_check import api_paths
from tests.deploy.dockerfile import ROOT, Stage, ignore_patterns, stages
from tests.deploy.lockfile import LOCK_PATH, installed_closure, project_requirements, read_pins

HEALTH_PATHS = api_paths(health.router)
#: Where `make` points MENAGERIE_ROOT, and what docs/deployment.md's --build-context names.
LOCAL_MENAGERIE = ROOT.parent / "shared" / "menagerie"


@pytest.fixture(scope="module")
def image() -> list[Stage]:
    return stages()


def test_multi_stage_slim_image(image: list[Stage]) -> None:
    by_name = {stage.name: stage for stage in image}
    base = image[-1].base
    while base in by_name:  # follow FROM <stage> to the image it starts from
        base = by_name[base].base
    assert len(image) >= 2 and "slim" in base, base
    runtime = image[-1]
    # Build tools stay behind: the runtime stage installs nothing and copies the venv.
    assert not any("pip install" in run for run in runtime.all("RUN"))
    assert any(copy.startswith("--from=") and "/opt/venv" in copy for copy in runtime.all("COPY"))


def test_runs_as_non_root(image: list[Stage]) -> None:
    (user,) = image[-1].all("USER")
    assert user.split(":")[0] not in {"root", "0"}


def test_healthcheck_is_the_liveness_route(image: list[Stage]) -> None:
    (check,) = image[-1].all("HEALTHCHECK")
    (path,) = re.findall(r"http://127\.0\.0\.1:%s(/[\w/]+)", check)
    assert path in HEALTH_PATHS
    # The port: CMPDB_PORT, else Settings' default, as `cmpdb serve` does.
    (variable, default) = re.findall(r"environ\.get\('(\w+)', '(\d+)'\)", check)[0]
    prefix = Settings.model_config["env_prefix"]
    assert variable == prefix + "PORT" and int(default) == Settings.model_fields["port"].default
    assert f"EXPOSE {default}" in f"EXPOSE {' '.join(image[-1].all('EXPOSE'))}"


def test_menagerie_models_are_in_the_image(image: list[Stage]) -> None:
    runtime = image[-1]
    root = runtime.env()["MENAGERIE_ROOT"]
    copies = [c.split() for c in runtime.all("COPY")]
    assert ["--from=menagerie", f"/{MENAGERIE_ROBOT}", f"{root}/{MENAGERIE_ROBOT}"] in copies
    # `--build-context menagerie=DIR` replaces this stage, so DIR must have its layout.
    (download,) = [s for s in image if s.name == "menagerie"]
    assert download.base == "scratch"
    assert any(f"{MENAGERIE_ROBOT}/LICENSE" in run for s in image for run in s.all("RUN"))


def test_local_menagerie_fits_the_named_context() -> None:
    if not LOCAL_MENAGERIE.is_dir():
        pytest.skip(f"no local menagerie at {LOCAL_MENAGERIE}")
    assert (LOCAL_MENAGERIE / MENAGERIE_ROBOT / "LICENSE").is_file()


def test_image_installs_from_the_lock(image: list[Stage]) -> None:
    copied = {word for s in image for c in s.all("COPY") for word in c.split()}
    installs = [run for s in image for run in s.all("RUN") if "pip install" in run]
    assert LOCK_PATH.name in copied
    assert any(f"-c {LOCK_PATH.name}" in run for run in installs), installs
    # The pins hold for the interpreter they were resolved on: the image's must be the same.
    (locked,) = re.findall(r"resolved for CPython (\d+\.\d+)", LOCK_PATH.read_text())
    assert image[0].base.startswith(f"python:{locked}-"), (image[0].base, locked)
    ignored = ignore_patterns()
    sources = {LOCK_PATH.name, "pyproject.toml", "README.md"}
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    packages = pyproject["tool"]["setuptools"]["packages"]["find"]["include"]
    sources |= {pattern.rstrip("*") for pattern in packages}
    sources |= set(pyproject["project"].get("license-files", []))  # setuptools fails without
    for source in sources:
        assert source in copied or f"./{source}" in copied, f"{source} is not copied"
        assert not any(fnmatch.fnmatch(source, p) for p in ignored), f"{source} is ignored"


def test_lock_pins_what_pyproject_asks_for() -> None:
    pins = read_pins(LOCK_PATH.read_text())
    for requirement in project_requirements():
        if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
            name = canonicalize_name(requirement.name)
            assert name in pins, f"{name} is not in {LOCK_PATH.name}: run `make lock`"
            assert requirement.specifier.contains(pins[name], prereleases=True), requirement


def test_lock_matches_the_environment() -> None:
    """CI installs with the lock, so a mismatch means pyproject or the venv moved on."""
    pins = read_pins(LOCK_PATH.read_text())
    closure = installed_closure(project_requirements())
    drift = {
        name: (pins.get(name), closure.get(name))
        for name in pins.keys() | closure.keys()
        if pins.get(name) != closure.get(name)
    }
    assert drift == {}, f"(locked, installed) differ: run `make lock`: {drift}"


def test_make_installs_with_the_lock() -> None:
    makefile = (ROOT / "Makefile").read_text()
    (lock_var,) = re.findall(rf"^(\w+) :?= {re.escape(LOCK_PATH.name)}$", makefile, re.M)
    (stamp_rule,) = re.findall(r"^\$\(STAMP\):.*\n((?:\t.*\n)+)", makefile, re.M)
    assert f"-c $({lock_var})" in stamp_rule
    assert re.search(r"^lock:.*\n(?:\t.*\n)*\t.*tests\.deploy\.lockfile", makefile, re.M)
