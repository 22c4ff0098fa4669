"""The package's layers, read from the source: the library never imports its command line,
the experiments' machinery imports no domain, and no two modules import each other
(directly or through others)."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports() -> dict[str, set[str]]:
    """Every module of biris -> the biris modules it imports (at any depth of its code,
    function-level imports included; a ``from pkg import name`` of a submodule counts as
    importing that submodule)."""
    modules = {_module_name(p): p for p in (SRC / "biris").rglob("*.py")}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {a.name for a in node.names if a.name.startswith("biris")}
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.startswith("biris"):
                    deps.add(node.module)
                    deps |= {
                        f"{node.module}.{a.name}"
                        for a in node.names
                        if f"{node.module}.{a.name}" in modules
                    }
        graph[name] = {d for d in deps if d in modules and d != name}
    return graph


def test_the_library_imports_no_command_module():
    bad = [
        f"{m} imports {d}"
        for m, deps in _imports().items()
        if not m.startswith("biris.cli")
        for d in deps
        if d.startswith("biris.cli")
    ]
    assert not bad, bad


DOMAINS = ("biris.agents", "biris.gridworld", "biris.integrations")
"""The packages of what jobs compute, which the sweep machinery must not import."""


def _within(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _domain_imports(graph: dict[str, set[str]]) -> list[str]:
    """The edges from ``biris.experiments`` (sweep, store, runner, the kinds' plugin API)
    into a domain of ``DOMAINS``."""
    return [
        f"{m} imports {d}"
        for m, deps in sorted(graph.items())
        if _within(m, "biris.experiments")
        for d in sorted(deps)
        if any(_within(d, p) for p in DOMAINS)
    ]


def test_the_experiments_import_no_domain():
    """The built-in kinds live beside their domain and are found by name, so the sweep,
    the store and the runner run every kind alike, a kind of one's own included."""
    bad = _domain_imports(_imports())
    assert not bad, bad


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import circles of ``graph`` found by a depth-first walk."""
    state: dict[str, int] = {}
    cycles = []

    def visit(m, path):
        state[m] = 1
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append(path[path.index(d) :] + [d])
            elif d not in state:
                visit(d, [*path, d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    return cycles


def test_no_import_circle():
    graph = _imports()
    # a package's __init__ re-exports its modules lazily: it is not a real edge back
    graph = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    assert not _cycles(graph), [" -> ".join(c) for c in _cycles(graph)]


def test_the_walk_sees_real_imports():
    """The checks above would pass on an empty graph: the walk must find known edges."""
    graph = _imports()
    assert "biris.agents.result" in graph["biris.report.mujoco"]
    assert "biris.gridworld.cell" in graph["biris.gridworld.harness"]
    assert "biris.experiments.runner" in graph["biris.cli._pipeline"]  # a function-level one
    assert "biris.experiments.kinds" in graph["biris.gridworld.kind"]  # a domain's kind
    assert _domain_imports({"biris.experiments.runner": {"biris.agents.result", "biris.errors"}})
    assert _domain_imports({"biris.experiments": {"biris.gridworld"}})
    assert not _domain_imports({"biris.experimental": {"biris.agents"}})
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c", "a"]]
