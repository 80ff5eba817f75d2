"""The package's folders are its layers: imports run one way, with no cycle and none upward.

The import graph is read from the source with ``ast``: every ``import`` and ``from ...
import`` of a springfem module, at module level or inside a function (an import moved into a
function to dodge a cycle is still a cycle), and every string constant that names a module of
the package (the tables that ``importlib.import_module`` reads: lazy attributes, commands,
benchmarks; a dotted name, so that a key ``"springfem"`` is no import). ``from springfem import
io`` counts as an import of ``springfem.io``; ``from springfem import relax`` (a name, not a
module) as an import of the package ``springfem`` itself. An ``importlib`` call with a computed
name is refused unless its module names its targets in such a table.
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "springfem"

#: The layers, lowest first: each a list of folders (packages) or top-level modules. A module
#: may import modules of its own layer or of lower ones, never of a higher one.
LAYERS = [
    ("base", ["springfem.errors", "springfem.version", "springfem.progress",
              "springfem.lattices", "springfem.elements"]),
    ("energy", ["springfem.energy"]),
    ("io", ["springfem.io"]),
    ("solvers", ["springfem.solvers"]),
    ("analysis", ["springfem.analysis"]),
    ("protocols", ["springfem.protocols"]),
    ("scene", ["springfem.scene"]),
    ("runs", ["springfem.runs"]),
    ("api", ["springfem"]),  # springfem/__init__.py: lattices, Model, Constraints, relax
    ("studies", ["springfem.bench", "springfem.reproduce"]),
    ("commands", ["springfem.commands", "springfem.__main__"]),
]

#: The only modules at the top of the package; everything else lives in a layer's folder.
TOP_LEVEL = {"springfem", "springfem.__main__", "springfem.errors", "springfem.version",
             "springfem.progress"}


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


def _is_dynamic_import(node):
    """A call of ``importlib.import_module`` or ``__import__`` with a computed name."""
    if not isinstance(node, ast.Call) or not node.args:
        return False
    f = node.func
    name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else ""
    return name in ("import_module", "__import__") and not isinstance(node.args[0], ast.Constant)


def _targets(node, here, modules):
    """The dotted names a node imports (or names as a module), with a flag for tables."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names], False
    if isinstance(node, ast.ImportFrom):
        base = node.module or ""
        if node.level:  # relative: from . import x, from ..y import z
            base = ".".join(here[:len(here) - node.level + 1] + ([base] if base else []))
        return [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                for a in node.names], False
    if isinstance(node, ast.Constant) and isinstance(node.value, str) \
            and node.value.startswith("springfem.") and node.value in modules:
        return [node.value], True
    return [], False


def import_graph():
    """``{module: {imported module: line}}`` over the package's own modules.

    Raises AssertionError for an ``importlib`` call with a computed name in a module that
    names no module of the package in a string constant (an import the graph cannot see).
    """
    modules = _modules()
    graph = {}
    for module, path in modules.items():
        here = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
        edges, tables, dynamic = {}, False, []
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if _is_dynamic_import(node):
                dynamic.append(node.lineno)
            targets, table = _targets(node, here, modules)
            for target in targets:
                if target == "springfem" or target.startswith("springfem."):
                    found = _resolve(target, modules)
                    if found is not None and found != module:
                        edges.setdefault(found, node.lineno)
                        tables |= table
        assert not dynamic or tables, \
            f"{module} imports a computed module name at line {dynamic[0]}: name its " \
            "targets in a table of string constants so the import graph sees them"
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
    """(index, name) of the layer of ``module``, or None when no layer holds it."""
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


def test_the_graph_sees_imports_inside_functions_and_import_tables():
    # the reader itself: a function-level import, a relative one and a name table are edges
    graph = import_graph()
    assert "springfem.elements.bars" in graph["springfem.elements"]
    assert "springfem.elements._batch" in graph["springfem.elements.bars"]
    assert "springfem.solvers.krylov" in graph["springfem.solvers.methods"]  # inside a function
    assert "springfem.runs.ensemble" in graph["springfem"]  # the lazy attribute table
    assert "springfem.commands.sweep" in graph["springfem.commands.cli"]  # COMMANDS
    cycle = find_cycle({"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}})
    assert cycle == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b": 1}, "b": {}, "c": {"a": 1, "b": 2}}) is None


def test_a_computed_import_name_is_told_apart():
    code = "import importlib\n\ndef load(name):\n    return importlib.import_module(name)\n"
    assert _is_dynamic_import(ast.parse(code).body[1].body[0].value)
    assert not _is_dynamic_import(ast.parse("importlib.import_module('x')").body[0].value)


def test_no_import_cycle():
    graph = import_graph()
    cycle = find_cycle(graph)
    assert cycle is None, f"import cycle: {_describe(cycle, graph)}"


def test_every_module_lives_in_a_layer_folder():
    missing = [m for m in import_graph() if layer_of(m) is None]
    assert not missing, f"modules in no layer (add them to LAYERS in {Path(__file__).name}): " \
                        f"{missing}"
    loose = sorted(m for m in _modules() if m.count(".") == 1 and m not in TOP_LEVEL
                   and not (PACKAGE / m.split(".")[1]).is_dir())
    assert not loose, f"modules outside the layer folders: {loose}"
    for _, prefixes in LAYERS:
        for prefix in prefixes:
            rel = prefix.split(".")[1:]
            assert prefix in TOP_LEVEL or (PACKAGE.joinpath(*rel) / "__init__.py").is_file(), \
                f"layer folder {prefix} does not exist"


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


def _packages():
    return sorted(m for m, path in _modules().items() if path.name == "__init__.py")


@pytest.mark.parametrize("name", _packages())
def test_no_package_attribute_shadows_its_submodule(name):
    # ``springfem.relax`` is the function and no module of that name exists; a package that
    # re-exported a function under a submodule's name would hide the module
    package = importlib.import_module(name)
    for info in pkgutil.iter_modules(package.__path__):
        if info.name in vars(package):
            value = vars(package)[info.name]
            assert getattr(value, "__name__", None) == f"{name}.{info.name}", \
                f"{name}.{info.name} is {value!r}, not the submodule"


def test_the_readme_layout_lists_every_package_in_layer_order():
    text = (ROOT / "README.md").read_text().split("## Layout", 1)[1].split("\n## ", 1)[0]
    rows = [re.findall(r"`(springfem(?:\.\w+)?)`", line.split("|")[1])
            for line in text.splitlines() if line.startswith("| `springfem")]
    listed = [name for row in rows for name in row]
    top = {m for m in _packages() if m.count(".") == 1} | (TOP_LEVEL - {"springfem",
                                                                         "springfem.__main__"})
    assert set(listed) == top
    order = [layer_of(name)[0] for name in listed]
    assert order == sorted(order), list(zip(listed, order))


def test_test_files_have_distinct_basenames():
    # tests/ has no packages: pytest imports each test file by its basename, so two files of
    # the same name in different folders stop the collection of the whole suite
    names = [p.name for p in (ROOT / "tests").rglob("test_*.py")]
    assert sorted({n for n in names if names.count(n) > 1}) == []
