"""The layers of the code and what each may import, imports inside functions included:

    learning <- db <- jobs / services <- api <- cli;  the client <- the API's schemas only.

Around them: ``server.experiments`` (the paper's experiments) and ``server.reports`` use the
core only; ``web_viewer`` adapts ``db``; ``cmpdb`` gathers the client and the core. Every
layer may use the small base modules (version, extras, logs, settings, database URLs). No
module of ours imports another that imports it back, however deep the import sits: an
import inside a function hides a cycle from Python, not from this test.
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("server", "db", "web_viewer", "cmpdb")
#: Leaf modules every layer may import (they import nothing of ours beyond each other).
BASE = ("server", "server.extras", "server.logs", "server.settings", "server.database_url")
#: The layers, most specific prefix first.
LAYERS = {
    "server.learning": "learning",
    "server.experiments": "experiments",
    "server.reports": "reports",
    "db.vocabulary": "vocabulary",
    "db": "db",
    "server.jobs": "jobs",
    "server.services": "services",
    "server.api.schemas": "schemas",
    "server.access": "api",
    "server.api": "api",
    "server.client": "client",
    "server.cli": "cli",
    "web_viewer": "viewer",
    "cmpdb": "cmpdb",
}
#: What each layer may import besides itself and BASE.
ALLOWED = {
    "learning": set(),
    "experiments": {"learning"},
    "reports": {"experiments", "learning"},
    "vocabulary": set(),
    "db": {"vocabulary", "learning"},
    "jobs": {"db", "vocabulary", "learning"},
    "services": {"jobs", "db", "vocabulary", "learning"},
    # The schemas spell the closed vocabularies (statuses, roles) and the core's bounds.
    "schemas": {"vocabulary", "learning"},
    # The API starts the live view's process (server/api/viewer_process.py).
    "api": {"schemas", "services", "jobs", "db", "vocabulary", "learning", "viewer"},
    "client": {"schemas"},
    "viewer": {"db", "vocabulary", "learning"},
    "cmpdb": {"client", "learning"},
    "cli": {
        *("api", "schemas", "client", "services", "jobs", "db", "vocabulary", "learning"),
        *("experiments", "reports", "viewer"),
        "cmpdb",  # `cmpdb robot-client` runs the robot side: cmpdb.runtime on a stand-in
    },
    "base": set(),
}


def _name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@cache
def modules() -> dict[str, Path]:
    return {_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def _module_of(name: str) -> str | None:
    """The module of ours that importing ``name`` loads (its longest known prefix)."""
    parts = name.split(".")
    for end in range(len(parts), 0, -1):
        if ".".join(parts[:end]) in modules():
            return ".".join(parts[:end])
    return None


@cache
def imports() -> dict[str, frozenset[str]]:
    """Module -> the modules of ours it imports anywhere in its body (functions included).
    ``from package import submodule`` is an import of the submodule."""
    graph: dict[str, frozenset[str]] = {}
    for module, path in modules().items():
        found: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            names: list[str] = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                for alias in node.names:
                    full = f"{node.module}.{alias.name}"
                    names.append(full if full in modules() else node.module)
            for name in names:
                target = _module_of(name) if name.partition(".")[0] in PACKAGES else None
                if target is not None and target != module:
                    found.add(target)
        graph[module] = frozenset(found)
    return graph


def layer(module: str) -> str:
    if module in BASE:
        return "base"
    for prefix, name in LAYERS.items():
        if module == prefix or module.startswith(prefix + "."):
            return name
    raise AssertionError(f"{module}: add its layer to LAYERS")


def test_the_scan_sees_the_layers() -> None:
    # A scan that found nothing would pass vacuously.
    graph = imports()
    assert "server.learning.sim.engine" in graph["server.learning.learner"]
    assert "db.engine" in graph["server.jobs.execute"]
    assert {layer(m) for m in modules()} == set(ALLOWED)


def test_each_layer_imports_only_the_layers_below_it() -> None:
    upward = {
        f"{module} -> {target}"
        for module, targets in imports().items()
        for target in targets
        if layer(target) not in {layer(module), "base", *ALLOWED[layer(module)]}
    }
    assert upward == set(), sorted(upward)


def test_the_base_modules_import_only_each_other() -> None:
    for module in BASE:
        assert imports()[module] <= set(BASE), module


@pytest.mark.parametrize("client_module", ["server.client", "server.client.sync"])
def test_the_client_needs_the_schemas_only(client_module: str) -> None:
    # What importing the client loads, transitively: no routes, no database, no jobs.
    seen, todo = set(), [client_module]
    while todo:
        module = todo.pop()
        if module not in seen:
            seen.add(module)
            todo.extend(imports()[module])
    assert {layer(m) for m in seen} <= {"client", "schemas", "vocabulary", "learning", "base"}


def test_no_import_cycle_anywhere() -> None:
    graph, state, cycles = imports(), {}, []

    def visit(module: str, path: list[str]) -> None:
        state[module] = "open"
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                cycles.append([*path[path.index(target) :], target])
            elif target not in state:
                visit(target, [*path, target])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert cycles == [], [" -> ".join(c) for c in cycles]
