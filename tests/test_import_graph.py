"""The import graph of fieldsize and its built-in plugins: no cycle, and the line between core, plugins
and scoring code holds.

Read from the source with `ast`, so nothing is imported. An edge is an import that runs when its module is
imported (module level, outside `if TYPE_CHECKING:`); imports inside functions are deferred on purpose
and cannot form an import cycle, but they still count for the core/plugin/scoring rules.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = {"fieldsize": REPO / "fieldsize", "fieldsize_builtin": REPO / "plugins" / "fieldsize_builtin"}
SCORING = "fieldsize.evaluate"
MAY_SCORE = ("fieldsize.bench",)  # the benchmarks score against ground truth; nothing else in the core does


def module_files() -> dict[str, Path]:
    modules = {}
    for package, root in ROOTS.items():
        for path in root.rglob("*.py"):
            parts = list(path.relative_to(root).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            modules[".".join([package, *parts])] = path
    return modules


MODULES = module_files()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _targets(module: str, node: ast.Import | ast.ImportFrom) -> list[str]:
    """The project modules an import statement loads (a `from package import submodule` loads the submodule)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = node.module or ""
        if node.level:
            package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
            for _ in range(node.level - 1):
                package = package.rpartition(".")[0]
            base = f"{package}.{base}" if base else package
        names = [base] + [f"{base}.{alias.name}" for alias in node.names]
    found = []
    for name in names:
        # the module itself or the nearest project module above it (importing a.b.c imports a.b.c's file)
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name and name not in found:
            found.append(name)
    return found


def imports(module: str) -> tuple[set[str], set[str]]:
    """(modules imported when `module` is imported, every project module it imports anywhere)."""
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    eager: set[str] = set()
    everywhere: set[str] = set()

    def visit(node: ast.AST, at_import_time: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                targets = set(_targets(module, child)) - {module}
                everywhere.update(targets)
                if at_import_time:
                    eager.update(targets)
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                for part in child.body:  # annotations only: never run
                    visit(ast.Module(body=[part], type_ignores=[]), False)
                for part in child.orelse:
                    visit(ast.Module(body=[part], type_ignores=[]), at_import_time)
            elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                visit(child, False)
            else:
                visit(child, at_import_time)

    visit(tree, True)
    return eager, everywhere


GRAPH = {m: imports(m) for m in MODULES}


def _with_parents(name: str) -> set[str]:
    """Importing a.b.c first imports the packages a and a.b."""
    parts = name.split(".")
    return {".".join(parts[:k]) for k in range(1, len(parts) + 1)} & set(MODULES)


def find_cycle() -> list[str] | None:
    edges = {m: set().union(*(_with_parents(t) for t in eager)) - {m} if eager else set()
             for m, (eager, _) in GRAPH.items()}
    # a package's own __init__ runs before its submodules, so a submodule importing its parent is no cycle
    for m in edges:
        edges[m] -= {p for p in _with_parents(m) if p != m}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(edges[m]):
            if state.get(n) == 1:
                return stack[stack.index(n):] + [n]
            if n not in state and (cycle := visit(n)):
                return cycle
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (cycle := visit(m)):
            return cycle
    return None


def test_the_walk_sees_the_whole_package():
    assert {"fieldsize.survey", "fieldsize.fruit_stage", "fieldsize_builtin.trackers.iou_3d"} <= set(MODULES)
    eager, _ = GRAPH["fieldsize.fruit_stage"]
    assert "fieldsize.camera_motion" in eager and "fieldsize.fusion" in eager


def test_the_import_graph_has_no_cycle():
    assert find_cycle() is None, " -> ".join(find_cycle() or [])


def test_a_cycle_would_be_found(monkeypatch):
    monkeypatch.setitem(GRAPH, "fieldsize.tracks", (GRAPH["fieldsize.tracks"][0] | {"fieldsize.camera_motion"}, set()))
    cycle = find_cycle()
    assert cycle is not None and {"fieldsize.tracks", "fieldsize.camera_motion"} <= set(cycle)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m.startswith("fieldsize.") or m == "fieldsize"))
def test_the_core_imports_no_plugin_module(module):
    _, everywhere = GRAPH[module]
    assert not [m for m in everywhere if m.startswith("fieldsize_builtin")], f"{module} imports a plugin module"


def test_only_the_benchmarks_import_scoring_code():
    importers = {m for m, (_, everywhere) in GRAPH.items() if SCORING in everywhere}
    assert importers, "the scoring module is used by the benchmarks"
    assert all(m.startswith(MAY_SCORE) for m in importers), sorted(importers)
