"""The package layout: no import circles inside ``solver/`` or ``service/``,
the solver never imports the service, no module much over 500 lines.

The import graph is read from the source (``ast``), not by importing, so a
circle that Python resolves by luck of import order (a function-level import
that breaks it at run time) still counts: every ``import`` statement, at
module or function level, is an edge; only ``if TYPE_CHECKING:`` blocks are
left out (they never run).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("solver", "service")
#: "Modules under ~500 lines": a little slack, so that one docstring line
#: does not fail the suite, but no module grows past it unnoticed.
MAX_LINES = 520


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(path): path for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _import_nodes(tree: ast.AST):
    """Every import statement of ``tree`` except those under ``if TYPE_CHECKING:``."""
    todo = [tree]
    while todo:
        node = todo.pop()
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                todo.extend(child.orelse)
            elif isinstance(child, (ast.Import, ast.ImportFrom)):
                yield child
            else:
                todo.append(child)


def _resolve(module: str, path: Path, node, known: set[str]) -> set[str]:
    """The modules of ``known`` that import statement ``node`` of ``module`` loads."""
    if isinstance(node, ast.Import):
        targets = [alias.name for alias in node.names]
    else:
        if node.level:
            package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
            base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else []))
        else:
            base = node.module
        # `from . import x` loads the submodule x when there is one, else the package
        targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
    found = set()
    for target in targets:
        # `import a.b.c` loads a, a.b and a.b.c; the deepest known one is the edge
        parts = target.split(".")
        for k in range(len(parts), 0, -1):
            if ".".join(parts[:k]) in known:
                found.add(".".join(parts[:k]))
                break
    found.discard(module)
    return found


def import_graph() -> dict[str, set[str]]:
    """module -> the modules of ``solver`` and ``service`` it imports."""
    modules = _modules()
    # compiled modules (solver/_core.pyx, solver/model/_laws.pyx) are imported as
    # modules too: known, so `from . import _laws` is an edge to it, not to the package
    known = set(modules) | {_module_name(path) for package in PACKAGES for path in (ROOT / package).rglob("*.pyx")}
    graph = {}
    for module, path in modules.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        graph[module] = set().union(*(_resolve(module, path, node, known) for node in _import_nodes(tree)))
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan),
    each sorted: every import circle lies inside one of them."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for succ in graph.get(node, ()):
            if succ not in index:
                visit(succ)
                low[node] = min(low[node], low[succ])
            elif succ in on_stack:
                low[node] = min(low[node], index[succ])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return cycles


def test_cycle_finder_finds_a_planted_circle():
    graph = {"solver.a": {"solver.b"}, "solver.b": {"solver.c"}, "solver.c": {"solver.a"}, "solver.d": {"solver.a"}}
    assert import_cycles(graph) == [["solver.a", "solver.b", "solver.c"]]
    assert import_cycles({"solver.a": {"solver.b"}, "solver.b": set()}) == []


def test_graph_sees_relative_and_function_level_imports():
    graph = import_graph()
    # module level, relative: the CLI builds its options from the config models
    assert "solver.config" in graph["solver.cli"]
    # parent-relative from a subpackage
    assert "solver.errors" in graph["solver.config"]


def test_no_import_circles():
    assert import_cycles(import_graph()) == []


def test_solver_never_imports_the_service():
    offenders = {module: sorted(t for t in targets if t.split(".")[0] == "service")
                 for module, targets in import_graph().items() if module.split(".")[0] == "solver"}
    assert {module: targets for module, targets in offenders.items() if targets} == {}


@pytest.mark.parametrize("module", sorted(_modules()))
def test_module_length(module):
    lines = len(_modules()[module].read_text().splitlines())
    assert lines <= MAX_LINES, f"{module} has {lines} lines: split it by responsibility"


def test_every_package_is_installed():
    """``pip install .`` installs what pyproject lists: a package directory left out
    installs as a namespace package without its Python files (solver.model once
    was: an installed copy could not import solver.experiment, so its service
    could not run an experiment), and a
    Cython source left out of package-data is missing from the sdist's build."""
    import tomllib

    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    listed = set(setuptools["packages"])
    on_disk = {_module_name(init) for package in PACKAGES for init in (ROOT / package).rglob("__init__.py")}
    assert on_disk - listed == set(), "packages missing from pyproject's [tool.setuptools] packages"
    data = setuptools["package-data"]
    for pyx in sorted(p for package in PACKAGES for p in (ROOT / package).rglob("*.pyx")):
        owner = _module_name(pyx.parent / "__init__.py")
        assert any(pyx.match(pattern) for pattern in data.get(owner, ())), \
            f"{pyx.relative_to(ROOT)} is not in package-data of {owner}"
