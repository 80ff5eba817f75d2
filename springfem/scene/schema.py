"""The scene schema: every table resolved to its checked keys and defaults, once, by load_scene.

The ``[protocol]`` table is resolved by the protocol module it names: each protocol of
:mod:`springfem.protocols.registry` declares its keys (``KEYS``, key -> default), checks them
(``resolve``) and its cross-table rules (``check``).
Every key and its default is documented in ``docs/scenes.md``.
"""

from __future__ import annotations

import difflib
import importlib.util
import os
import stat
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from springfem.energy.terms import C_DEFAULT, HINGE_RANGE, K_THETA_DEFAULT
from springfem.errors import InputError
from springfem.lattices import MESH_EDGE
from springfem.lattices.superlattices import BASES as HIERARCHICAL_BASES
from springfem.lattices.superlattices import PATTERNS as HIERARCHICAL_PATTERNS
from springfem.lattices.validation import SPACING_RANGE, STIFFNESS_RANGE
from springfem.protocols.base import Scene, builder_lattice, mesh_lattice
from springfem.protocols.checks import (
    SceneError,
    boolean,
    check_keys,
    choice,
    integer,
    is_int,
    node,
    nonnegative,
    number,
    positive,
    show,
    string,
    table,
    vector,
)
from springfem.protocols.registry import PROTOCOLS, protocol, protocol_names, protocol_work
from springfem.protocols.work import check_steps
from springfem.scene.nodesets import node_set
from springfem.solvers import linalg
from springfem.solvers.methods import METHODS
from springfem.solvers.relaxation import GTOL

__all__ = ["Scene", "load_scene", "read_toml", "protocol", "protocol_names", "mesh_lattice",
           "TABLES", "LATTICE_TYPES", "BENDINGS", "K_THETA_DEFAULT", "C_DEFAULT"]

#: The tables of a scene, in the order they are resolved and printed.
TABLES = ("lattice", "energy", "start", "constraints", "loads", "solver", "protocol", "output")
#: Values of ``[lattice] type``.
LATTICE_TYPES = ("equilateral", "random", "puckered", "hierarchical", "mesh")
BENDINGS = ("none", "paper", "dihedral")
#: Largest ``[solver] maxiter``: ten times the largest default (FIRE's), so that a typo of
#: a few zeros cannot keep a run going for days.
MAX_ITERATIONS = 10**7

_GRID = ("equilateral", "random", "puckered", "hierarchical")
# key -> the variants it applies to (None: all). A key of another variant is an error.
_LATTICE_KEYS = {"type": None, "rows": _GRID, "cols": _GRID, "size": _GRID, "a": None,
                 "spread": ("random",), "seed": ("random", "hierarchical"),
                 "a_m": ("puckered",), "levels": ("hierarchical",), "ratio": ("hierarchical",),
                 "amplitudes": ("hierarchical",), "base": ("hierarchical",),
                 "pattern": ("hierarchical",),
                 "a_l": ("puckered",), "rotate": ("puckered",), "file": ("mesh",),
                 "degenerate": ("mesh",), "merge_points": ("mesh",),
                 "periodic": ("equilateral", "puckered"), "cells": ("equilateral", "puckered")}
_ENERGY_KEYS = {"k": None, "edge_springs": None, "bending": None, "C": ("paper",),
                "k_theta": ("dihedral",)}
_START_KEYS = {"noise": None, "seed": None}
_CONSTRAINT_KEYS = {"fixed": None, "lines": None, "planes": None, "prescribed": None}
_LOAD_KEYS = {"forces": None, "radial": None, "wall": None}
_OUTPUT_KEYS = {"vtu": None, "png": None, "pvd": None}



# --------------------------------------------------------------------------------------
# protocols: the modules of springfem.protocols that declare a NAME
# --------------------------------------------------------------------------------------


def _protocol_keys():
    """Key of any protocol -> the protocols it applies to (``type``: all)."""
    keys = {"type": None}
    for name, module in PROTOCOLS.items():
        for key in module.KEYS:
            keys[key] = (*keys.get(key, ()), name)
    return keys


def _resolve_protocol(t):
    where = "[protocol]"
    typ = choice(f"{where} type", t.get("type", "relax"), protocol_names())
    module = protocol(typ)
    retired = getattr(module, "RENAMED", {})
    for key in t:
        if key in retired:
            raise SceneError(f"{where} {key}", retired[key])
    check_keys(where, t, _protocol_keys(), typ, "protocol type")
    return {"type": typ, **module.resolve(t)}


# --------------------------------------------------------------------------------------
# the other tables
# --------------------------------------------------------------------------------------


def _resolve_lattice(t, base_dir):
    where = "[lattice]"
    typ = choice(f"{where} type", t.get("type", "random"), LATTICE_TYPES)
    check_keys(where, t, _LATTICE_KEYS, typ)
    out = {"type": typ}
    periodic = boolean(f"{where} periodic", t.get("periodic", False))
    if periodic:
        out["periodic"] = True
        for key in ("rows", "cols", "size"):
            if key in t:
                raise SceneError(f"{where} {key}", "a periodic lattice has no rows or cols: "
                                                  "give cells = [n1, n2] (cells per side)")
        cells = t.get("cells", [1, 1])
        if (not isinstance(cells, list | tuple) or len(cells) != 2
                or not all(is_int(c) and c >= 1 for c in cells)):
            raise SceneError(f"{where} cells", f"expected two integers >= 1, got {show(cells)}")
        out["cells"] = [int(c) for c in cells]
    elif "cells" in t:
        raise SceneError(f"{where} cells", "applies only to a periodic lattice (periodic = true)")
    elif typ != "mesh":
        if "size" in t:  # shorthand: rows = cols = size
            both = [key for key in ("rows", "cols") if key in t]
            if both:
                raise SceneError(f"{where} size", f"give either size or {' and '.join(both)}, "
                                                  "not both (size = n means rows = cols = n)")
            size = integer(f"{where} size", t["size"], 2)
            t = {**t, "rows": size, "cols": size}
        out["rows"] = integer(f"{where} rows", t.get("rows", 8), 2)
        out["cols"] = integer(f"{where} cols", t.get("cols", 8), 2)
    out["a"] = None if typ == "mesh" and "a" not in t else _spacing(f"{where} a", t.get("a", 1.0))
    if typ == "random":
        out["spread"] = number(f"{where} spread", t.get("spread", 0.1),
                               lambda x: 0 <= x < 2, "a number in [0, 2)")
        out["seed"] = integer(f"{where} seed", t.get("seed", 0), 0)
    elif typ == "puckered":
        out["a_m"] = positive(f"{where} a_m", t.get("a_m", 1.05))
        out["a_l"] = positive(f"{where} a_l", t.get("a_l", 1.15))
        out["rotate"] = boolean(f"{where} rotate", t.get("rotate", True))
    elif typ == "hierarchical":
        out.update(_resolve_hierarchical(where, t))
    elif typ == "mesh":
        if "file" not in t:
            raise SceneError(f"{where} file", "missing: type 'mesh' needs a mesh file")
        path = Path(string(f"{where} file", t["file"])).expanduser()
        path = (path if path.is_absolute() else Path(base_dir) / path).resolve()
        if not path.exists():
            raise SceneError(f"{where} file", f"mesh file not found: {path}")
        if not path.is_file():
            raise SceneError(f"{where} file", f"{path} is not a regular file (a FIFO, a device "
                                              "or a folder): give a mesh file")
        out["file"] = str(path)
        out["degenerate"] = choice(f"{where} degenerate", t.get("degenerate", "error"),
                                   ("error", "drop"))
        # unset: merged for .stl files only (from_mesh's default)
        out["merge_points"] = (None if t.get("merge_points") is None
                               else boolean(f"{where} merge_points", t["merge_points"]))
    return out


def _resolve_hierarchical(where, t):
    """The keys of a ``type = "hierarchical"`` lattice (:func:`springfem.lattices.hierarchical`)."""
    out = {"levels": integer(f"{where} levels", t.get("levels", 2), 0),
           "ratio": number(f"{where} ratio", t.get("ratio", 3), lambda x: 1 < x <= 1e3,
                           "a number in (1, 1000]"),
           "base": choice(f"{where} base", t.get("base", "puckered"), HIERARCHICAL_BASES),
           "pattern": choice(f"{where} pattern", t.get("pattern", "puckered"),
                             HIERARCHICAL_PATTERNS),
           "seed": integer(f"{where} seed", t.get("seed", 0), 0)}
    amplitudes = t.get("amplitudes", [1.0] * out["levels"])
    if not isinstance(amplitudes, list | tuple) or len(amplitudes) != out["levels"]:
        raise SceneError(f"{where} amplitudes", f"expected a list of {out['levels']} numbers "
                                                f"(one per level), got {show(amplitudes)}")
    out["amplitudes"] = [nonnegative(f"{where} amplitudes[{i}]", v)
                         for i, v in enumerate(amplitudes)]
    return out


def _resolve_energy(t, a, mesh=None):
    """``[energy]``; for a state springfem wrote (``mesh.saved_bending``) its bending and
    hinge constants are the defaults."""
    where = "[energy]"
    saved = getattr(mesh, "saved_bending", None) or {}
    bending = choice(f"{where} bending", t.get("bending", saved.get("bending", "none")),
                     BENDINGS)
    check_keys(where, t, _ENERGY_KEYS, bending, "bending")
    k = _stiffness(f"{where} k", t.get("k", 1.0))
    ratio = nonnegative(f"{where} edge_springs", t.get("edge_springs", 0.0))
    lo, hi = STIFFNESS_RANGE
    if ratio > 0 and not lo <= ratio * k <= hi:
        raise SceneError(f"{where} edge_springs", f"expected a ratio whose springs' stiffness "
                         f"(ratio x k) is in [{lo:g}, {hi:g}], got {show(ratio)} (forces that "
                         "far from 1 overflow or vanish when squared)")
    if ratio > 0 and mesh is not None and (mesh.spring_kind != MESH_EDGE).any():
        raise SceneError(f"{where} edge_springs", "the mesh already has edge springs (a state "
                                                  "springfem wrote): leave edge_springs out")
    out = {"k": k, "edge_springs": ratio, "bending": bending}
    same = saved.get("bending") == bending
    if bending == "paper":
        default = _saved_constant(saved, "C", same, k, C_DEFAULT * k * a**2)
        out["C"] = _stiffness(f"{where} C", t.get("C", default), a)
    elif bending == "dihedral":
        default = _saved_constant(saved, "k_theta", same, k, K_THETA_DEFAULT * k * a**2)
        out["k_theta"] = _stiffness(f"{where} k_theta", t.get("k_theta", default), a)
    return out


def _saved_constant(saved, name, same, k, default):
    """The state's hinge constant times ``k`` when it is one value of the same bending (a
    scene takes one value; the Python API takes one per hinge), else ``default``."""
    value = np.asarray(saved.get(name, 0.0))
    return k * float(value) if same and value.ndim == 0 else default


def _stiffness(key, v, a=None):
    """A stiffness in :data:`~springfem.lattices.validation.STIFFNESS_RANGE` or, with ``a``,
    a hinge constant whose ratio to ``a^2`` is in :data:`~springfem.energy.terms.HINGE_RANGE`."""
    lo, hi = STIFFNESS_RANGE if a is None else HINGE_RANGE
    v = positive(key, v)
    rel, what = (v, "a stiffness") if a is None else (v / a**2, "a value whose ratio to a^2 is")
    if not lo <= rel <= hi:
        raise SceneError(key, f"expected {what} in [{lo:g}, {hi:g}], got {show(v)} (forces "
                              "that far from 1 overflow or vanish when squared): rescale the units")
    return v


def _spacing(key, v):
    """A lattice spacing: a number in :data:`~springfem.lattices.validation.SPACING_RANGE`."""
    lo, hi = SPACING_RANGE
    v = positive(key, v)
    if not lo <= v <= hi:
        raise SceneError(key, f"expected a spacing in [{lo:g}, {hi:g}], got {show(v)} (lengths "
                              "that far from 1 overflow or vanish when squared)")
    return v


#: The largest ``[start] noise`` (units of a): a start far rougher than any sheet.
MAX_NOISE = 1000.0


def _resolve_start(t):
    check_keys("[start]", t, _START_KEYS)
    noise = number("[start] noise", t.get("noise", 1e-3), lambda x: 0 <= x <= MAX_NOISE,
                   f"a number in [0, {MAX_NOISE:g}] (the rms height of the start, units of a)")
    return {"noise": noise,
            "seed": integer("[start] seed", t.get("seed", 0), 0)}


def _solver_keys():
    """Key of ``[solver]`` -> the methods it applies to (None: all), from the method table."""
    keys = {"method": None,
            "backend": tuple(name for name, m in METHODS.items() if m.backends),
            "gtol": None, "gtol_abs": None, "maxiter": None}
    for name, m in METHODS.items():
        for o in m.all_options():
            keys[o.name] = keys.get(o.name, ()) + (name,)
    keys["require_converged"] = None
    return keys


def _resolve_solver(t, typ, n_nodes):
    where = "[solver]"
    method = choice(f"{where} method",
                    t.get("method", getattr(protocol(typ), "METHOD", "newton")), tuple(METHODS))
    check_keys(where, t, _solver_keys(), method, "method")
    m = METHODS[method]
    out = {"method": method}
    if m.backends:
        backend = t.get("backend")
        if backend is None:
            backend = linalg.default_backend(3 * n_nodes)
        out["backend"] = _check_backend(f"{where} backend", backend, m.backends)
    out["gtol"] = positive(f"{where} gtol", t.get("gtol", GTOL))
    # an absolute tolerance (energy / length) instead of gtol (units of k a)
    out["gtol_abs"] = (None if t.get("gtol_abs") is None
                       else positive(f"{where} gtol_abs", t["gtol_abs"]))
    out["maxiter"] = integer(f"{where} maxiter", t.get("maxiter", m.maxiter), 0)
    if out["maxiter"] > MAX_ITERATIONS:
        raise SceneError(f"{where} maxiter", f"{out['maxiter']} iterations per relaxation, more "
                         f"than the {MAX_ITERATIONS} a run may take (the largest default, "
                         f"FIRE's, is {max(x.maxiter for x in METHODS.values())})")
    # unset: the method table's default (None where the method chooses)
    for o in m.all_options():
        out[o.name] = o.default if t.get(o.name) is None else _option(where, o, t[o.name])
    out["require_converged"] = boolean(f"{where} require_converged",
                                       t.get("require_converged", False))
    return out


def _option(where, option, value):
    """A method option's value, checked by the method table's check."""
    key = f"{where} {option.name}"
    values = getattr(option.check, "values", None)
    if values is not None:  # with the scene's "did you mean" suggestion
        return choice(key, value, values)
    try:
        return option.check(key, value)
    except InputError as err:
        raise SceneError(key, err.message) from None


def _check_backend(key, backend, backends):
    backend = choice(key, backend, backends)
    if backend == "cholmod" and not linalg.have_cholmod():
        raise SceneError(key, "'cholmod' needs scikit-sparse, which is not installed "
                              "(use 'scipy' or 'krylov')")
    if backend == "krylov" and importlib.util.find_spec("springfem.solvers.krylov") is None:
        raise SceneError(key, "'krylov' is not available in this installation")
    return backend


def _records(where, v, n, vec_key, nonzero):
    """A list of tables ``{node = i, <vec_key> = [x, y, z]}``."""
    if not isinstance(v, list | tuple):
        raise SceneError(where, f"expected a list of tables {{node = i, {vec_key} = [x, y, z]}}, "
                                f"got {show(v)}")
    out = []
    for j, rec in enumerate(v):
        key = f"{where}[{j}]"
        rec = table(key, rec)
        check_keys(key, rec, {"node": None, vec_key: None})
        for field in ("node", vec_key):
            if field not in rec:
                raise SceneError(f"{key}.{field}", "missing (required)")
        out.append({"node": node(f"{key}.node", rec["node"], n),
                    vec_key: vector(f"{key}.{vec_key}", rec[vec_key], nonzero)})
    return out


def _resolve_constraints(t, n, lattice_of):
    where = "[constraints]"
    check_keys(where, t, _CONSTRAINT_KEYS)
    out = {"fixed": node_set(f"{where} fixed", t.get("fixed", []), n, lattice_of)}
    for name, vec_key, nonzero in (("lines", "direction", True), ("planes", "normal", True),
                                   ("prescribed", "position", False)):
        out[name] = _records(f"{where} {name}", t.get(name, []), n, vec_key, nonzero)
    _one_constraint_each(where, out)
    return out


def _one_constraint_each(where, out):
    """Refuse the first node (in table order) that takes a second constraint (linear time)."""
    names = list(_CONSTRAINT_KEYS)
    if sum(len(out[name]) for name in names) < 2:
        return
    nodes = np.array(out["fixed"] + [r["node"] for name in names[1:] for r in out[name]],
                     dtype=np.int64)
    ordered = np.sort(nodes)
    if not (ordered[1:] == ordered[:-1]).any():
        return
    kind = np.repeat(np.arange(len(names)), [len(out[name]) for name in names])
    _, first, inverse = np.unique(nodes, return_index=True, return_inverse=True)
    again = np.flatnonzero(first[inverse] != np.arange(len(nodes)))
    if len(again):
        p = again[0]
        name, owner, i = names[kind[p]], names[kind[first[inverse[p]]]], int(nodes[p])
        how = "twice" if owner == name else f"in both {owner} and {name}"
        raise SceneError(f"{where} {name}", f"node {i} is constrained {how}: a node "
                                            "takes at most one constraint")


def _potential(where, t, n, radial, lattice_of):
    """A ``radial`` or ``wall`` table: strength (required), geometry vectors, nodes."""
    t = table(where, t)
    vectors = ({"point": [0.0, 0.0, 0.0], "axis": [1.0, 0.0, 0.0]} if radial
               else {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]})
    known = {"strength": None, **({"radius": None} if radial else {}), **dict.fromkeys(vectors),
             "nodes": None}
    check_keys(where, t, known)
    if "strength" not in t:
        raise SceneError(f"{where}.strength", "missing (required)")
    # a radial pull of strength 0 is a valid first step of a ramp; a wall needs s > 0
    out = {"strength": (nonnegative if radial else positive)(f"{where}.strength", t["strength"])}
    if radial:
        out["radius"] = nonnegative(f"{where}.radius", t.get("radius", 0.0))
    for name, default in vectors.items():
        out[name] = vector(f"{where}.{name}", t.get(name, default), nonzero=name != "point")
    out["nodes"] = node_set(f"{where}.nodes", t.get("nodes", "all"), n, lattice_of,
                            allow_all=True)
    return out


def _resolve_loads(t, n, lattice_of):
    where = "[loads]"
    check_keys(where, t, _LOAD_KEYS)
    out = {"forces": _records(f"{where} forces", t.get("forces", []), n, "force", False),
           "radial": None, "wall": None}
    if t.get("radial") is not None:
        out["radial"] = _potential(f"{where} radial", t["radial"], n, True, lattice_of)
    if t.get("wall") is not None:
        out["wall"] = _potential(f"{where} wall", t["wall"], n, False, lattice_of)
    return out


class _SceneLattice:
    """The scene's lattice, built when a named node set first needs its points."""

    def __init__(self, spec, mesh):
        self.spec, self.lattice = spec, mesh

    def __call__(self, key):
        if self.spec.get("periodic"):
            raise SceneError(key, "named node sets and regions need a finite sheet: a "
                                  "periodic lattice has no boundary; list node indices")
        if self.lattice is None:
            self.lattice = builder_lattice(self.spec)
        return self.lattice


def _resolve_output(t):
    check_keys("[output]", t, _OUTPUT_KEYS)
    out = {name: None if t.get(name) is None else string(f"[output] {name}", t[name], f".{name}")
           for name in _OUTPUT_KEYS}
    for name, v in out.items():
        if v is not None and (Path(v).is_absolute() or ".." in Path(v).parts):
            raise SceneError(f"[output] {name}", f"{v!r} leaves the output folder (--out): "
                                                 "give a relative path without '..'")
    return out


def _check_combination(s, n_nodes):
    """Cross-table rules every protocol shares, then the protocol's own (its ``check``)."""
    typ = s["protocol"]["type"]
    module = protocol(typ)
    periodic = s["lattice"].get("periodic", False)
    if periodic != getattr(module, "PERIODIC", False):
        cells = [n for n, m in PROTOCOLS.items() if getattr(m, "PERIODIC", False)]
        which = " or ".join(map(repr, cells))
        raise SceneError("[lattice] periodic" if periodic else "[protocol] type",
                         f"a periodic lattice runs only the {which} protocol, and that "
                         "protocol needs [lattice] periodic = true")
    if s["output"]["pvd"] is not None and not getattr(module, "SERIES", False):
        series = [n for n, m in PROTOCOLS.items() if getattr(m, "SERIES", False)]
        raise SceneError("[output] pvd", "a PVD series is written only by the protocols "
                                         + ", ".join(map(repr, series)))
    if hasattr(module, "check"):
        module.check(s, n_nodes)
    check_steps(protocol_work(s, n_nodes))  # before anything is allocated


def load_scene(scene, *, base_dir=None):
    """Validate a scene and fill in every default.

    Parameters
    ----------
    scene : str, path-like or mapping
        A TOML file, or the same structure as a dict (a resolved scene is returned as it
        is; a plain dict holding a resolved scene is resolved again, which is idempotent).
    base_dir : path-like, optional
        Folder that relative mesh paths are relative to. Default: the scene file's folder,
        or the current directory for a dict.

    Returns
    -------
    Scene
        One dict per table of :data:`TABLES`, each with every key that applies to the
        declared variants; keys without a value (no output asked for, automatic trust
        radius, no radial potential) hold None. Mesh paths are made absolute.

    Raises
    ------
    SceneError
        For a missing or unreadable file, a TOML syntax error, an unknown table or key, a
        key of another variant, a wrong type or an out-of-range value, a node index outside
        the lattice, or a missing mesh file; the message starts with the key.
    """
    if isinstance(scene, Scene):
        return scene
    if isinstance(scene, Mapping):
        raw, base = scene, Path.cwd() if base_dir is None else Path(base_dir)
    else:
        raw, path = read_toml(scene)
        base = path.parent if base_dir is None else Path(base_dir)
    raw = table("scene", raw)
    for name in raw:
        if name not in TABLES:
            close = difflib.get_close_matches(str(name), TABLES, n=1, cutoff=0.6)
            hint = f"did you mean [{close[0]}]?" if close else f"tables: {', '.join(TABLES)}"
            raise SceneError(f"[{name}]", f"unknown table ({hint})")
    t = {name: table(f"[{name}]", raw.get(name, {})) for name in TABLES}
    s = {"protocol": _resolve_protocol(t["protocol"])}
    s["lattice"] = _resolve_lattice(t["lattice"], base)
    mesh = None
    if s["lattice"]["type"] == "mesh":
        mesh = mesh_lattice(s["lattice"])
        s["lattice"]["a"] = float(mesh.a)
        n_nodes = mesh.n_nodes
    elif s["lattice"].get("periodic"):
        lat = s["lattice"]
        per_cell = 1 if lat["type"] == "equilateral" else 6 if lat["rotate"] else 3
        n_nodes = per_cell * lat["cells"][0] * lat["cells"][1]
    else:
        n_nodes = s["lattice"]["rows"] * s["lattice"]["cols"]
    s["energy"] = _resolve_energy(t["energy"], s["lattice"]["a"], mesh)
    s["start"] = _resolve_start(t["start"])
    lattice_of = _SceneLattice(s["lattice"], mesh)
    s["constraints"] = _resolve_constraints(t["constraints"], n_nodes, lattice_of)
    s["loads"] = _resolve_loads(t["loads"], n_nodes, lattice_of)
    s["solver"] = _resolve_solver(t["solver"], s["protocol"]["type"], n_nodes)
    s["output"] = _resolve_output(t["output"])
    _check_combination(s, n_nodes)
    out = Scene((name, s[name]) for name in TABLES)
    out.mesh = mesh
    return out


#: The largest scene file read (bytes): a scene is a few kB; a list of 10^6 node indices
#: takes about 8 MB.
MAX_SCENE_BYTES = 32 * 2**20
#: The deepest nesting of arrays and tables in a scene file (a scene needs 4).
MAX_DEPTH = 16


def read_toml(path):
    """(the parsed tables, the path) of a scene file; SceneError naming the file.

    Only a regular file of at most :data:`MAX_SCENE_BYTES` is read (not a FIFO or a
    device), and its arrays and tables nest at most :data:`MAX_DEPTH` deep.
    """
    path = Path(os.fspath(path))
    try:
        text = _read_scene_file(path).decode("utf-8")
    except FileNotFoundError:
        raise SceneError(str(path), "scene file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), f"cannot read the scene file ({err})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), f"TOML syntax error: {err}") from None
    except RecursionError:  # the parser recurses once per level of nesting
        data = None
    if data is None or _too_deep(data):
        raise SceneError(str(path), f"the TOML nests arrays or tables more than {MAX_DEPTH} "
                                    "deep: a scene needs at most 4 levels")
    if not data:
        raise SceneError(str(path), "the scene file is empty (no tables): give at least a "
                                    "[lattice] table (docs/scenes.md)")
    return data, path


def _read_scene_file(path):
    """The bytes of a regular file of at most MAX_SCENE_BYTES; SceneError otherwise."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # opening a FIFO must not wait
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise SceneError(str(path), "not a regular file (a FIFO, a device or a folder): "
                                    "give a scene file")
    with os.fdopen(fd, "rb") as f:
        data = f.read(MAX_SCENE_BYTES + 1)
    if len(data) > MAX_SCENE_BYTES:
        raise SceneError(str(path), f"the scene file has {os.stat(path).st_size} bytes, more "
                                    f"than the {MAX_SCENE_BYTES} a scene file may have")
    return data


def _too_deep(data):
    """Whether arrays and tables nest deeper than MAX_DEPTH in parsed TOML (no recursion)."""
    level = [data]  # the arrays and tables at depth 0, 1, ...
    for _ in range(MAX_DEPTH + 1):
        if not level:
            return False
        level = [v for x in level for v in (x.values() if isinstance(x, dict) else x)
                 if isinstance(v, dict | list)]
    return bool(level)
