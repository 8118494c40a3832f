"""The package's import graph: no cycle among robot_safety's modules.

Each module's source is parsed (not imported) for its imports of ``robot_safety.*``:

- module-level imports, which run when the module is imported (those under ``if
  TYPE_CHECKING:`` are for the type checker only and left out);
- function-level imports (in a function, a method or a lambda), which run when it is called:
  listed separately (``python tests/test_imports.py`` prints both lists).

Importing ``a.b.c`` also runs the packages ``a.b`` and ``a`` first, so an import of a submodule
is also an edge to each package above it, except the packages the importing module is itself
inside (they are being imported already: a package importing its own submodules is no cycle).

Neither graph may have a cycle. A function-level import that closes a cycle would be allowed
only as a deliberate lazy import of an optional heavy dependency, listed in ``DELIBERATE_LAZY``
with its reason; there are none.

Modules named by a string (imported with ``importlib`` when first needed) are not import
statements; ``NAMED_BY_STRING`` lists every one, and the test fails on a new one, so that no
dependency hides there: the package's public names (``robot_safety.load_config``, imported on
first use so that ``import robot_safety`` stays light), a registry's provider (the module
registering the bundled entries, imported on the registry's first lookup; the registry uses
nothing of it) and the bundled plants' classes (their Pinocchio and MuJoCo imports happen when an
arm is built).
"""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "robot_safety"

#: (importer, imported) function-level edges allowed to close a cycle -> why. None.
DELIBERATE_LAZY: dict[tuple[str, str], str] = {}

#: Strings naming a module of the package (``importlib``), by the module holding them.
NAMED_BY_STRING: dict[str, set[str]] = {
    "robot_safety": {  # where each public name lives (robot_safety._EXPORTS)
        "robot_safety.api", "robot_safety.barrier", "robot_safety.config",
        "robot_safety.contact", "robot_safety.export", "robot_safety.filters",
        "robot_safety.ik", "robot_safety.metrics", "robot_safety.plants",
        "robot_safety.plants.base", "robot_safety.registry", "robot_safety.replay",
        "robot_safety.robot", "robot_safety.solvers", "robot_safety.trajectory"},
    "robot_safety.registry": {  # the providers of the bundled entries
        "robot_safety.filters", "robot_safety.solvers", "robot_safety.plants",
        "robot_safety.contact", "robot_safety.robot"},
    "robot_safety.plants": {  # the bundled plants' classes, imported when first built
        "robot_safety.plants.point_mass:PointMassPlant", "robot_safety.plants.arm:ArmPlant",
        "robot_safety.plants.mujoco:MujocoPlant"},
}


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The package module an imported dotted name runs (a name inside a module: that module)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(module: str) -> tuple[set[str], set[str]]:
    """``module``'s (module-level, function-level) imports of package modules, parents added."""
    path = MODULES[module]
    is_package = path.name == "__init__.py"
    top: set[str] = set()
    lazy: set[str] = set()

    def targets(node: ast.Import | ast.ImportFrom) -> list[str]:
        if isinstance(node, ast.Import):
            return [alias.name for alias in node.names]
        base = node.module or ""
        if node.level:  # relative: from the importing module's package
            package = module if is_package else module.rpartition(".")[0]
            for _ in range(node.level - 1):
                package = package.rpartition(".")[0]
            base = f"{package}.{base}" if base else package
        # ``from a import b`` runs a, and a.b when b is a submodule
        return [base, *(f"{base}.{alias.name}" for alias in node.names)]

    def add(name: str, into: set[str]) -> None:
        target = _resolve(name)
        if target is None:
            return
        own_packages = {module.rsplit(".", i)[0] for i in range(module.count(".") + 1)}
        chain = [target.rsplit(".", i)[0] for i in range(target.count(".") + 1)]
        into.update(m for m in chain if m in MODULES and m not in own_packages)

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child.test):
                for stmt in child.orelse:
                    visit_one(stmt, in_function)
                continue
            visit_one(child, in_function)

    def visit_one(child: ast.AST, in_function: bool) -> None:
        if isinstance(child, (ast.Import, ast.ImportFrom)):
            for name in targets(child):
                if name == "robot_safety" or name.startswith("robot_safety."):
                    add(name, lazy if in_function else top)
        inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef,
                                                  ast.Lambda))
        visit(child, inner)

    visit(ast.parse(path.read_text(encoding="utf-8")), False)
    return top, lazy - top


def import_graphs() -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """Module -> its module-level imports, and module -> its function-level ones."""
    top, lazy = {}, {}
    for module in MODULES:
        top[module], lazy[module] = _imports(module)
    return top, lazy


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def strongconnect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                strongconnect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(graph) + 100))
    try:
        for v in sorted(graph):
            if v not in index:
                strongconnect(v)
    finally:
        sys.setrecursionlimit(limit)
    return found


def _cycle_path(graph: dict[str, set[str]], component: list[str]) -> str:
    """One cycle through a component, as ``a -> b -> ... -> a`` (for the failure message)."""
    members, start = set(component), component[0]
    path, seen = [start], {start}
    while True:
        nxt = sorted(w for w in graph[path[-1]] if w in members)
        back = [w for w in nxt if w in seen]
        if back:
            first = path.index(back[0])
            return " -> ".join([*path[first:], back[0]])
        path.append(nxt[0])
        seen.add(nxt[0])


def test_the_parser_sees_the_imports():
    top, lazy = import_graphs()
    assert "robot_safety.errors" in top["robot_safety.config.loading"]
    assert "robot_safety.config" in top["robot_safety.contact"]  # the package above a submodule
    assert "robot_safety.registry" in top["robot_safety.config.schema"]
    assert "robot_safety.solvers.socp_cvxpy" in lazy["robot_safety.solvers"]
    assert "robot_safety.filters.registry" not in top["robot_safety.registry"]  # TYPE_CHECKING
    assert not cycles({"a": {"b"}, "b": {"c"}, "c": set()})
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_cycle_among_module_level_imports():
    top, _ = import_graphs()
    found = cycles(top)
    assert not found, "module-level import cycles:\n" + "\n".join(
        _cycle_path(top, c) for c in found)


def test_no_cycle_with_function_level_imports():
    top, lazy = import_graphs()
    both = {m: top[m] | {t for t in lazy[m] if (m, t) not in DELIBERATE_LAZY} for m in MODULES}
    found = cycles(both)
    assert not found, "import cycles through function-level imports:\n" + "\n".join(
        _cycle_path(both, c) for c in found)


def test_the_ground_floor_imports_nothing_above_it():
    """The registries and the config types import only errors (and each other)."""
    top, lazy = import_graphs()
    floor = {"robot_safety.errors", "robot_safety.registry", "robot_safety.config",
             *(m for m in MODULES if m.startswith("robot_safety.config."))}
    for module in sorted(floor):
        above = (top[module] | lazy[module]) - floor
        assert not above, f"{module} imports {sorted(above)} from above the ground floor"
    assert top["robot_safety.registry"] == {"robot_safety.errors"}


_NAMED = re.compile(r"robot_safety(\.[A-Za-z_]\w*)+(:[A-Za-z_]\w*)?")


def test_modules_named_by_string_are_the_listed_ones():
    found: dict[str, set[str]] = {}
    for module, path in MODULES.items():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) \
                    and _NAMED.fullmatch(node.value):
                found.setdefault(module, set()).add(node.value)
    assert found == NAMED_BY_STRING
    for names in found.values():
        for name in names:
            assert _resolve(name.partition(":")[0]) == name.partition(":")[0], name


def test_each_provider_fills_its_registry():
    import robot_safety.registry as reg

    for registry in (reg.FILTERS, reg.SOLVERS, reg.PLANTS, reg.CONTACT_LAWS, reg.ROBOTS):
        assert registry.provider in NAMED_BY_STRING["robot_safety.registry"]
        assert len(registry) >= 3, registry


if __name__ == "__main__":  # the graphs, for reading
    top_level, function_level = import_graphs()
    for name in sorted(MODULES):
        print(name)
        print("    module level:  ", ", ".join(sorted(top_level[name])) or "-")
        print("    function level:", ", ".join(sorted(function_level[name])) or "-")
    print("cycles (module level):", cycles(top_level) or "none")
    print("cycles (with function level):",
          cycles({m: top_level[m] | function_level[m] for m in MODULES}) or "none")
