"""What a fresh install gets: a license, every import declared in the base or the extra of its
part of the code, no test tool outside ``dev``, and ``import cmpdb``."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from functools import cache
from importlib import import_module
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

import cmpdb
from tests.deploy.dockerfile import stages

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
PROJECT = PYPROJECT["project"]
NAME = canonicalize_name(PROJECT["name"])
EXTRAS: dict[str, list[str]] = PROJECT["optional-dependencies"]
#: The packages a wheel installs (pyproject's setuptools include, without the globs).
PACKAGES = tuple(
    p.rstrip("*") for p in PYPROJECT["tool"]["setuptools"]["packages"]["find"]["include"]
)
#: The extras a deployment may install; ``dev`` is them and the tools of DEV_TOOLS.
RUNTIME_EXTRAS = ("server", "team", "viewer", "reports")
DEV_TOOLS = {
    "pytest",
    "pytest-xdist",
    "hypothesis",
    "ruff",
    "mypy",
    "pyyaml",
    "schemathesis",
    "playwright",
    "movement-primitives",  # bench/dmp_fit's comparison
    "pytransform3d",
}
#: The extras each part of the code needs beyond the base install (the longest matching
#: path prefix wins). The base is the learning core: ``import cmpdb`` for library users.
NEEDS: dict[str, tuple[str, ...]] = {
    "cmpdb/": (),
    "cmpdb/robot_client.py": ("server",),  # `cmpdb robot-client`: the HTTP client
    "server/__init__.py": (),
    "server/extras.py": (),
    "server/cli/__init__.py": (),  # imports nothing: server.cli.main loads without typer
    "server/cli/main.py": (),  # the console script: says what to install
    "server/cli/__main__.py": (),  # python -m server.cli: the same
    "server/learning/": (),
    "server/experiments/": (),  # the paper's experiments: the core's imports only
    "server/": ("server",),
    "db/": ("server",),
    "db/__init__.py": (),
    "db/vocabulary.py": (),  # the enums: web_viewer shares them
    "server/jobs/distributed.py": ("server", "team"),
    "server/jobs/team_worker.py": ("server", "team"),
    "web_viewer/": ("viewer",),
    "web_viewer/database.py": ("server", "viewer"),  # the viewer's adapter on db/
    "server/reports/": ("reports",),
}


def _distributions(lines: list[str]) -> set[str]:
    """The distributions ``lines`` require, a ``cmpdb[...]`` line replaced by its extras."""
    found: set[str] = set()
    for line in lines:
        requirement = Requirement(line)
        name = canonicalize_name(requirement.name)
        if name == NAME:
            for extra in requirement.extras:
                found |= _distributions(EXTRAS[extra])
        else:
            found.add(name)
    return found


BASE = _distributions(PROJECT["dependencies"])
RUNTIME = BASE.union(*(_distributions(EXTRAS[extra]) for extra in RUNTIME_EXTRAS))
DEV = _distributions(EXTRAS["dev"])


def needs_of(path: str) -> tuple[str, ...]:
    """The extras of the part of the code ``path`` (relative to ROOT) belongs to."""
    prefixes = [prefix for prefix in NEEDS if path.startswith(prefix)]
    assert prefixes, f"{path}: add its part of the code to NEEDS"
    return NEEDS[max(prefixes, key=len)]


def allowed(path: str) -> set[str]:
    """The distributions the file ``path`` may import: the base's and its extras'."""
    return BASE.union(*(_distributions(EXTRAS[extra]) for extra in needs_of(path)))


def _sources() -> list[tuple[str, ast.Module]]:
    return [
        (str(path.relative_to(ROOT)), ast.parse(path.read_text(), str(path)))
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
    ]


def _imported(node: ast.AST) -> list[str]:
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
        return [node.module]
    return []


@cache
def third_party_imports() -> dict[str, set[str]]:
    """``{top-level module: files importing it}`` over PACKAGES, stdlib and our own left out
    (``if TYPE_CHECKING`` imports count: mypy needs them installed)."""
    found: dict[str, set[str]] = {}
    for path, tree in _sources():
        for node in ast.walk(tree):
            for name in _imported(node):
                top = name.partition(".")[0]
                if top not in sys.stdlib_module_names and top not in PACKAGES:
                    found.setdefault(top, set()).add(path)
    return found


def _import_time_statements(body: list[ast.stmt]) -> list[ast.stmt]:
    """The statements that run when the module is imported: not those in functions, nor
    under ``if TYPE_CHECKING``."""
    found: list[ast.stmt] = []
    for node in body:
        found.append(node)
        if isinstance(node, ast.If):
            test = node.test
            checking = isinstance(test, ast.Name) and test.id == "TYPE_CHECKING"
            found += _import_time_statements(node.orelse if checking else node.body + node.orelse)
        elif isinstance(node, ast.Try):
            blocks = [node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)]
            found += _import_time_statements([stmt for block in blocks for stmt in block])
        elif isinstance(node, ast.With | ast.ClassDef):
            found += _import_time_statements(node.body)
    return found


def _own_files(module: str) -> list[str]:
    """The files of ours that importing ``module`` runs: each package's ``__init__`` too."""
    parts = module.split(".")
    files = []
    for depth in range(1, len(parts) + 1):
        base = ROOT.joinpath(*parts[:depth])
        for candidate in (base / "__init__.py", base.with_suffix(".py")):
            if candidate.is_file():
                files.append(str(candidate.relative_to(ROOT)))
    return files


def test_the_scan_sees_the_core_dependencies() -> None:
    # A scan that finds nothing would pass the tests below vacuously.
    assert {"numpy", "mujoco", "fastapi", "sqlalchemy", "viser"} <= third_party_imports().keys()


def test_every_import_is_a_declared_runtime_dependency() -> None:
    providers = packages_distributions()
    undeclared = {}
    for module, files in sorted(third_party_imports().items()):
        dists = {canonicalize_name(d) for d in providers.get(module, [])}
        if not dists & RUNTIME:
            undeclared[module] = (sorted(dists) or "not installed", sorted(files)[:3])
    assert undeclared == {}, f"add to pyproject's dependencies or an extra: {undeclared}"


def test_each_part_imports_only_the_base_and_its_extras() -> None:
    # The learning core imports numpy, mujoco, scipy, ...; the API fastapi (extra "server");
    # web_viewer viser ("viewer"): a base install must not need what only an extra brings.
    providers = packages_distributions()
    outside: dict[str, set[str]] = {}
    for path, tree in _sources():
        for node in ast.walk(tree):
            for name in _imported(node):
                top = name.partition(".")[0]
                if top in sys.stdlib_module_names or top in PACKAGES:
                    continue
                if not {canonicalize_name(d) for d in providers.get(top, [])} & allowed(path):
                    outside.setdefault(path, set()).add(top)
    assert outside == {}, f"declare it in the file's extra, or move the file: {outside}"


def test_import_time_imports_need_no_other_extra() -> None:
    # What runs when a module is imported may need only the module's extras: the API starts
    # without "team" and "viewer", `import cmpdb` needs none. An import inside a function may
    # reach further: server/extras.py's needs() names the extra when it is missing.
    crossing = {}
    for path, tree in _sources():
        own = set(needs_of(path))
        for node in _import_time_statements(tree.body):
            for name in _imported(node):
                if name.partition(".")[0] not in PACKAGES:
                    continue
                for target in _own_files(name):
                    if not set(needs_of(target)) <= own:
                        crossing[path] = (target, needs_of(target))
    assert crossing == {}, crossing


def test_extras_are_the_documented_ones_and_dev_has_them_all() -> None:
    assert set(EXTRAS) == {*RUNTIME_EXTRAS, "dev"}
    assert {extra for need in NEEDS.values() for extra in need} == set(RUNTIME_EXTRAS)
    (everything,) = [
        r for r in map(Requirement, EXTRAS["dev"]) if canonicalize_name(r.name) == NAME
    ]
    assert everything.extras == set(RUNTIME_EXTRAS)  # `make test` checks every part
    assert RUNTIME <= BASE | DEV


def test_dev_tools_are_in_no_runtime_extra() -> None:
    assert DEV_TOOLS <= DEV - RUNTIME, DEV_TOOLS & RUNTIME
    for extra in RUNTIME_EXTRAS:
        assert not _distributions(EXTRAS[extra]) & DEV_TOOLS, extra
    assert not BASE & DEV_TOOLS


def test_no_runtime_package_imports_a_test_only_one() -> None:
    providers = packages_distributions()
    dev_only = {
        module
        for module, dists in providers.items()
        if {canonicalize_name(d) for d in dists} & (DEV - RUNTIME)
    }
    assert {"pytest", "hypothesis", "schemathesis", "playwright", "yaml"} <= dev_only
    leaked = {m: sorted(f) for m, f in third_party_imports().items() if m in dev_only}
    assert leaked == {}, leaked


def test_make_run_installs_the_service_without_dev_tools() -> None:
    makefile = (ROOT / "Makefile").read_text()
    variables = dict(re.findall(r"^(\w+) :?= (.*)$", makefile, re.M))
    run_extras = variables["RUN_EXTRAS"].split(",")
    # The embedded default: the API, its viewer child, and docs/learning.md's `cmpdb reproduce`.
    assert set(run_extras) == {"server", "viewer", "reports"}
    rules = dict(re.findall(r"^(\S+):(.*)$", makefile, re.M))
    assert rules["run"].split() == ["$(RUN_STAMP)"]
    (run_install,) = re.findall(r"^\$\(RUN_STAMP\):.*\n((?:\t.*\n)+)", makefile, re.M)
    assert "-c $(LOCK)" in run_install and "'.[$(RUN_EXTRAS)]'" in run_install
    assert "dev" not in run_install
    # `make test`'s install covers `make run`'s, so it marks both as done.
    (dev_install,) = re.findall(r"^\$\(STAMP\):.*\n((?:\t.*\n)+)", makefile, re.M)
    assert "'.[dev]'" in dev_install and "$(RUN_STAMP)" in dev_install.splitlines()[-1]
    assert variables["STAMP"] != variables["RUN_STAMP"]


def test_the_image_installs_the_service_extras_without_dev_tools() -> None:
    (deps,) = [stage for stage in stages() if stage.name == "deps"]
    (extras,) = [arg.partition("=")[2] for arg in deps.all("ARG") if arg.startswith("CMPDB_")]
    assert extras.split(",") == ["server", "team", "viewer"]
    assert any("$CMPDB_EXTRAS" in run and "-c constraints.txt" in run for run in deps.all("RUN"))


#: Hides installed modules from a child interpreter, as if their extra were not installed.
_ABSENT = """
import importlib.abc, sys
class Absent(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.partition(".")[0] in {absent!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
sys.meta_path.insert(0, Absent())
"""


def _without(absent: set[str], code: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-c", _ABSENT.format(absent=absent) + code],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


@pytest.mark.parametrize(
    ("extra", "absent", "code"),
    [
        ("server", {"typer"}, "import server.cli.app"),
        ("server", {"httpx"}, "import cmpdb; cmpdb.CmpdbClient"),
        ("team", {"procrastinate"}, "import server.jobs.distributed"),
        ("team", {"psycopg"}, "from db.engine import Database; Database.connect(URL)"),
        ("viewer", {"viser"}, "from web_viewer import LiveView"),
        ("reports", {"matplotlib"}, "import server.reports.reach"),
    ],
)
def test_a_missing_extra_is_named(extra: str, absent: set[str], code: str) -> None:
    done = _without(absent, f"URL = 'postgresql+psycopg://cmpdb@127.0.0.1:9/cmpdb'\n{code}")
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("server.extras.MissingExtraError: "), done.stderr
    assert f"pip install 'cmpdb[{extra}]'" in last and repr(min(absent)) in last


def test_the_command_without_the_server_extra_says_what_to_install() -> None:
    done = _without({"typer"}, "from server.cli.main import main\nmain()")
    assert done.returncode == 1
    assert done.stderr == (
        "cmpdb: the cmpdb command needs 'typer', from cmpdb's [server] extra: "
        "pip install 'cmpdb[server]' (in a checkout: pip install -e '.[server]')\n"
    )
    (script,) = PROJECT["scripts"].values()
    assert script == "server.cli.main:main"


def test_serve_without_the_viewer_extra_starts_the_view_off() -> None:
    code = (
        "import logging; logging.basicConfig(level=logging.INFO)\n"
        "from server.api.viewer_process import start_viewer_process\n"
        "from server.settings import Settings\n"
        "print(start_viewer_process(Settings(viewer_port=8080)))\n"
    )
    done = _without({"viser"}, code)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "None"
    assert "live view: off, viser is not installed: pip install 'cmpdb[viewer]'" in done.stderr


def test_the_native_sources_ship_with_their_packages() -> None:
    # The compiled cores build on first use from their C++ sources (the exact engine's loop,
    # the runtime's step and cmp_step.h, the header C++ robot loops include): a wheel without
    # them would run numpy and leave a robot loop nothing to include.
    data = PYPROJECT["tool"]["setuptools"]["package-data"]
    sources = [
        path
        for package in PACKAGES
        for pattern in ("*.cc", "*.h")
        for path in sorted((ROOT / package).rglob(pattern))
    ]
    assert {"cmp_loop.cc", "cmp_runtime.cc", "cmp_step.h"} <= {path.name for path in sources}
    for path in sources:
        shipped = [
            pattern
            for package, patterns in data.items()
            if path.is_relative_to(ROOT.joinpath(*package.split(".")))
            for pattern in patterns
            if path.relative_to(ROOT.joinpath(*package.split("."))).match(pattern)
        ]
        assert shipped, f"{path.relative_to(ROOT)}: add it to pyproject's package-data"


def test_license_matches_pyproject() -> None:
    assert PYPROJECT["project"]["license"] == "MIT"
    assert PYPROJECT["project"]["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 the cmpdb authors" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS"' in text


def test_cmpdb_reexports_the_user_facing_names() -> None:
    sources = cmpdb._SOURCES
    assert set(cmpdb.__all__) == set(sources)
    for name in cmpdb.__all__:
        assert getattr(cmpdb, name) is getattr(import_module(sources[name]), name), name
    assert {"CmpdbClient", "AsyncCmpdbClient", "Dmp", "TorquePrimitive", "learn"} <= set(dir(cmpdb))


def test_import_cmpdb_is_lazy() -> None:
    # A fresh interpreter: this one has imported everything already.
    probe = (
        "import sys, cmpdb\n"
        "heavy = [m for m in ('mujoco', 'numpy', 'httpx', 'server.client') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
        "cmpdb.Dmp\n"
        "assert 'numpy' in sys.modules and 'mujoco' not in sys.modules\n"
        "try:\n"
        "    cmpdb.nope\n"
        "except AttributeError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=60
    ).stdout
    assert "module 'cmpdb' has no attribute 'nope'" in out
