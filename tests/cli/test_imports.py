"""The import graph of server/cli: no cycle, counting the imports inside functions too (the
remote commands had one, hidden that way), and remote/options.py imports no CLI module."""

from __future__ import annotations

import ast
from collections.abc import Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CLI = ROOT / "server" / "cli"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(source: str, module: str, *, is_package: bool) -> set[str]:
    """Every module ``source`` names in an import, at any depth of its code; ``from a import
    b`` gives both ``a`` and ``a.b`` (``b`` may be a module)."""
    found: set[str] = set()
    package = module if is_package else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: from the package, up level - 1
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def import_graph(sources: Mapping[str, tuple[str, bool]]) -> dict[str, set[str]]:
    """Module -> the modules of ``sources`` it imports (its package's ``__init__`` aside:
    Python runs that one first, whatever the module imports)."""
    graph: dict[str, set[str]] = {}
    for module, (source, is_package) in sources.items():
        targets = imported(source, module, is_package=is_package) & set(sources)
        graph[module] = {t for t in targets if t != module and not module.startswith(t + ".")}
    return graph


def find_cycle(graph: Mapping[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as the modules along it (first one repeated at the end)."""
    done: set[str] = set()
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        if module in path:
            return [*path[path.index(module) :], module]
        if module in done:
            return None
        path.append(module)
        for target in sorted(graph.get(module, ())):
            if cycle := visit(target):
                return cycle
        path.pop()
        done.add(module)
        return None

    for module in sorted(graph):
        if cycle := visit(module):
            return cycle
    return None


def cli_sources() -> dict[str, tuple[str, bool]]:
    return {
        module_name(path): (path.read_text(), path.name == "__init__.py")
        for path in sorted(CLI.rglob("*.py"))
    }


def test_the_cli_imports_no_module_that_imports_it_back() -> None:
    graph = import_graph(cli_sources())
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph) or ())
    # The walk sees the app's registrations and imports made inside a function.
    assert {"server.cli.local.db", "server.cli.remote.cmps"} <= graph["server.cli.app"]
    assert "server.cli.app" in graph["server.cli.main"]  # main() imports it when it runs


def test_options_and_the_package_import_no_cli_module() -> None:
    graph = import_graph(cli_sources())
    assert graph["server.cli.remote.options"] == set()
    assert not [n for n in ast.walk(ast.parse((CLI / "__init__.py").read_text())) if _is_import(n)]


def _is_import(node: ast.AST) -> bool:
    return isinstance(node, ast.Import | ast.ImportFrom)


def test_a_cycle_through_an_import_inside_a_function_is_found() -> None:
    """The shape cli_remote.py had: a module-level import one way, a function's the other."""
    sources = {
        "server.cli.remote": ("", True),
        "server.cli.remote.base": ("def register():\n    from .jobs import jobs\n", False),
        "server.cli.remote.jobs": ("from server.cli.remote.base import connect\n", False),
    }
    cycle = find_cycle(import_graph(sources))
    assert cycle is not None and set(cycle) == {"server.cli.remote.base", "server.cli.remote.jobs"}
