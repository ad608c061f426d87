"""The package's folders are its layers: engine, data, training, tools. A layer imports from the layers below
it only (the engine from none), and the shared modules at the top of the package from no layer at all."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "nerf_lab"
#: Each layer and the layers it may import from (besides itself and the shared top-level modules).
MAY_IMPORT = {"engine": set(), "data": {"engine"}, "training": {"engine", "data"},
              "tools": {"engine", "data", "training"}}
SHARED = {"errors", "files", "seeding", "visualize"}


def imported_modules(path: Path) -> set[str]:
    """Every ``nerf_lab...`` module ``path`` imports, at its top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("nerf_lab"):
            names.add(node.module if node.module != "nerf_lab" else f"nerf_lab.{node.names[0].name}")
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names if alias.name.startswith("nerf_lab"))
    return names


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in MAY_IMPORT else None


def test_each_layer_imports_only_from_the_layers_below_it():
    crossings = []
    for path in sorted(PACKAGE.rglob("*.py")):
        relative = path.relative_to(PACKAGE)
        own = relative.parts[0] if len(relative.parts) > 1 else None
        allowed = MAY_IMPORT.get(own, set()) | {own}
        for module in imported_modules(path):
            target = layer_of(module)
            if own is None and module.split(".")[1] in SHARED:
                continue
            if own is None and target is not None:  # a shared module reaching into a layer
                crossings.append(f"{relative} imports {module}")
            elif target is not None and target not in allowed:
                crossings.append(f"{relative} imports {module}")
    assert not crossings, crossings


def test_every_module_sits_in_a_layer_or_is_shared():
    loose = {p.stem for p in PACKAGE.glob("*.py")} - SHARED - {"__init__"}
    assert not loose, f"modules outside the layers: {sorted(loose)}"
    assert {p.name for p in PACKAGE.iterdir() if p.is_dir() and not p.name.startswith("__")} == set(MAY_IMPORT)


def test_the_check_sees_an_import_inside_a_function(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("def f():\n    from nerf_lab.training.run import train\n    import nerf_lab.tools.render\n")
    assert imported_modules(module) == {"nerf_lab.training.run", "nerf_lab.tools.render"}


def import_graph() -> dict[str, set[str]]:
    """Each nerf_lab module -> the nerf_lab modules it imports (at its top or inside a function)."""
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        name = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts).removesuffix(".__init__")
        modules[name] = path
    graph = {}
    for name, path in modules.items():
        deps = set()
        for module in imported_modules(path):
            while module not in modules and "." in module:  # ``from nerf_lab.x import name`` names a module x
                module = module.rsplit(".", 1)[0]
            if module in modules and module != name:
                deps.add(module)
        graph[name] = deps
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles of ``graph``: its strongly connected components of more than one module."""
    order, low, stack, found = {}, {}, [], []

    def visit(node: str) -> None:
        order[node] = low[node] = len(order)
        stack.append(node)
        for dep in graph[node]:
            if dep not in order:
                visit(dep)
                low[node] = min(low[node], low[dep])
            elif dep in stack:
                low[node] = min(low[node], order[dep])
        if low[node] == order[node]:
            component = []
            while (member := stack.pop()) != node:
                component.append(member)
            if component:
                found.append(sorted([node, *component]))

    for node in graph:
        if node not in order:
            visit(node)
    return found


def test_no_module_imports_one_that_imports_it_back():
    graph = import_graph()
    assert len(graph) > 60 and "nerf_lab.training.callbacks" in graph["nerf_lab.training.run"]  # edges are seen
    assert not cycles(graph), cycles(graph)
    # and the check finds a cycle where there is one
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
