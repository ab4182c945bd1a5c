"""The package's import graph: no cycle, and a core free of plugins."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "llmdr"
CORE = ("types", "errors", "specs", "grid", "instance", "generators", "distances", "validator", "env",
        "observations", "policies", "pibt", "detection", "strategies", "joint", "knots", "lacam", "methods", "recording",
        "events", "results", "runner", "tracefile", "outputs", "native")
PLUGINS = ("learned", "llm", "bench", "render", "cli", "integrations")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports_of(path: Path) -> set[str]:
    """Every ``llmdr...`` module imported anywhere in the file (function-level imports included)."""
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("llmdr")}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            if base.startswith("llmdr"):
                found.add(base)
                found |= {f"{base}.{a.name}" for a in node.names}
    return found


def graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    return {name: {m for m in imports_of(path) if m in modules and m != name} for name, path in modules.items()}


def test_the_import_graph_has_no_cycle() -> None:
    g = graph()
    # a package's __init__ re-exports its modules; an edge module -> its own package __init__ is not a cycle
    edges = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in g.items()}
    state: dict[str, int] = {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        for dep in sorted(edges[node]):
            if state.get(dep) == 1:
                cycle = stack[stack.index(dep):] + [dep] if dep in stack else [node, dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, stack + [dep])
        state[node] = 2

    for module in sorted(edges):
        if module not in state:
            visit(module, [module])


@pytest.mark.parametrize("core", CORE)
def test_the_core_imports_no_plugin(core: str) -> None:
    g = graph()
    name = f"llmdr.{core}"
    assert name in g, f"{name} is not a module of the package"
    bad = sorted(d for d in g[name] if d.split(".")[1] in PLUGINS or d in ("llmdr.registry", "llmdr.api", "llmdr"))
    assert not bad, f"{name} imports {bad}"
