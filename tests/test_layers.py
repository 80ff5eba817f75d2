"""The package's imports run one way: no cycle, and every import points down the layers.

The import graph is read from the source with ``ast``: every ``import`` and ``from ...
import`` of a springfem module, at module level or inside a function (an import moved into a
function to dodge a cycle is still a cycle). ``from springfem import io`` counts as an
import of ``springfem.io``; ``from springfem import relax`` (a name, not a module) as an
import of the package ``springfem`` itself.

The protocol registry is the one upward link, and it is not an import statement:
``springfem.scene.schema`` finds the protocol modules by name (``pkgutil`` and
``importlib``), so a protocol can use the scene's checks and build step below it.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "springfem"

#: The layers, lowest first. A module may import modules of its own layer or of lower ones,
#: never of a higher one. A module belongs to the layer of the longest name listed that is
#: the module or one of its packages (``springfem.protocols`` covers every protocol).
LAYERS = [
    ("foundation", ["springfem.errors", "springfem.host", "springfem.threads",
                    "springfem.progress", "springfem.result", "springfem.linalg",
                    "springfem.intersection"]),
    ("lattices", ["springfem.lattices", "springfem.constraints", "springfem.cells"]),
    ("elements", ["springfem.elements", "springfem.contact"]),
    ("assembly", ["springfem.assembly", "springfem.potentials", "springfem.terms"]),
    ("model", ["springfem.model"]),
    ("solvers", ["springfem.spectrum", "springfem.steihaug", "springfem.krylov", "springfem.lagged",
                 "springfem.baselines", "springfem.plbfgs", "springfem.newton",
                 "springfem.flow"]),
    ("relax", ["springfem.relax"]),
    ("api", ["springfem"]),  # springfem/__init__.py: Lattice, Model, Constraints, relax
    ("analysis", ["springfem.geometry", "springfem.perimeter", "springfem.modes",
                  "springfem.periodic", "springfem.io", "springfem.ensemble",
                  "springfem.checkpoint", "springfem.starts"]),
    # what a protocol's scene part uses: value checks, per-table resolution, the build step
    ("scene schema", ["springfem.scene.checks", "springfem.scene.schema",
                      "springfem.scene.build"]),
    ("protocols", ["springfem.protocols"]),
    ("scenes", ["springfem.scene", "springfem.memory", "springfem.store",
                "springfem.executor", "springfem.sweep"]),
    ("studies", ["springfem.bench", "springfem.reproduce"]),
    ("cli", ["springfem.cli", "springfem.commands", "springfem.__main__"]),
]


def _modules():
    """Dotted module name -> source file, for every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name, modules):
    """The module that ``name`` (a module or a name inside one) is read from."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph():
    """``{module: {imported module: line}}`` over the package's own modules."""
    modules = _modules()
    graph = {}
    for module, path in modules.items():
        here = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        edges = {}
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from . import x, from ..y import z
                    base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            else:
                continue
            for target in targets:
                if target == "springfem" or target.startswith("springfem."):
                    found = _resolve(target, modules)
                    if found is not None and found != module:
                        edges.setdefault(found, node.lineno)
        graph[module] = edges
    return graph


def find_cycle(graph):
    """One import cycle as a list of modules (first == last), or None."""
    state = {}  # module -> 1 on the current path, 2 done

    def visit(module, path):
        state[module] = 1
        path.append(module)
        for target in sorted(graph.get(module, {})):
            if state.get(target) == 1:
                return path[path.index(target):] + [target]
            if target not in state:
                cycle = visit(target, path)
                if cycle:
                    return cycle
        path.pop()
        state[module] = 2
        return None

    for module in sorted(graph):
        if module not in state:
            cycle = visit(module, [])
            if cycle:
                return cycle
    return None


def layer_of(module):
    """(index, name) of the layer of ``module``, or None when no layer lists it."""
    best = None
    for k, (name, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if module == prefix or module.startswith(prefix + "."):
                if best is None or len(prefix) > best[2]:
                    best = (k, name, len(prefix))
    return None if best is None else best[:2]


def _describe(cycle, graph):
    return " -> ".join(f"{a} (line {graph[a][b]})" for a, b in zip(cycle, cycle[1:])) + \
        f" -> {cycle[-1]}"


def test_the_graph_sees_imports_inside_functions():
    # the reader itself: a function-level import and a relative one are edges too
    graph = import_graph()
    assert "springfem.elements.bars" in graph["springfem.elements"]
    assert "springfem.elements._batch" in graph["springfem.elements.bars"]
    assert "springfem.threads" in graph["springfem.reproduce"]  # imported inside a function
    cycle = find_cycle({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}})
    assert cycle == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": 1}, "b": {}, "c": {"a": 1, "b": 2}}) is None


def test_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle: {_describe(cycle, graph)}"


def test_every_module_has_a_layer():
    missing = [m for m in import_graph() if layer_of(m) is None]
    assert not missing, f"modules in no layer (add them to LAYERS in {Path(__file__).name}): " \
                        f"{missing}"


def test_imports_point_down_the_layers():
    graph = import_graph()
    upward = []
    for module, edges in sorted(graph.items()):
        mine = layer_of(module)
        for target, line in sorted(edges.items()):
            theirs = layer_of(target)
            if mine is not None and theirs is not None and theirs[0] > mine[0]:
                upward.append(f"{module} ({mine[1]}) imports {target} ({theirs[1]}) at "
                              f"line {line}")
    assert not upward, "imports against the layer order:\n" + "\n".join(upward)
