"""Scenes: a whole springfem run described by a TOML file or the same structure as a dict.

A scene has the tables ``[lattice]``, ``[energy]``, ``[start]``, ``[constraints]``, ``[loads]``,
``[solver]``, ``[protocol]`` and ``[output]``; every key and its default is documented in
``docs/scenes.md``. :func:`load_scene` validates a scene and fills in the defaults; the other
functions take a scene in any form (path, raw dict or resolved dict) and resolve it first.

- :func:`load_scene` -> the fully resolved scene (a plain nested dict, TOML-able);
- :func:`build_lattice` -> the declared :class:`~springfem.lattices.Lattice`;
- :func:`build` -> ``(lattice, model, constraints, x0)``, ready for :func:`springfem.relax`;
- :func:`run_scene` -> the JSON-able result of the scene's protocol, writing the outputs
  that the scene asks for.

Invalid scenes raise :class:`SceneError` (a ``ValueError``) whose message starts with the
offending key, e.g. ``[lattice] rows: expected an integer >= 2, got 'eight'``.

Examples
--------
>>> scene = load_scene({"lattice": {"type": "equilateral", "rows": 4, "cols": 4}})
>>> scene["solver"]["method"], scene["energy"]["bending"], scene["output"]["vtu"]
('newton', 'none', None)
>>> result = run_scene(scene)
>>> result["converged"], result["n_nodes"], result["energy"] < 1e-20
(True, 16, True)
>>> load_scene({"lattice": {"colums": 4}})
Traceback (most recent call last):
...
springfem.errors.SceneError: [lattice] colums: unknown key (did you mean 'cols'?)
"""

from __future__ import annotations

import contextlib
import difflib
import glob
import importlib.util
import inspect
import json
import math
import os
import re
import sys
import time
import tomllib
from collections.abc import Mapping
from numbers import Integral, Real
from pathlib import Path

import numpy as np

from springfem import io, lattices, linalg
from springfem.checkpoint import writable_dir
from springfem.constraints import Constraints
from springfem.errors import SceneError, StoreError
from springfem.model import Model
from springfem.relax import GTOL, MAXITER, METHODS, absolute_gtol, force_unit, relax

__all__ = ["SceneError", "load_scene", "build_lattice", "build", "run_scene", "dumps_scene",
           "dumps_toml",
           "TABLES", "LATTICE_TYPES", "PROTOCOLS", "SURFACES"]

#: The tables of a scene, in the order they are resolved and printed.
TABLES = ("lattice", "energy", "start", "constraints", "loads", "solver", "protocol", "output")
#: Values of ``[lattice] type``.
LATTICE_TYPES = ("equilateral", "random", "puckered", "mesh")
#: Values of ``[protocol] type`` that run today.
PROTOCOLS = ("relax", "shape", "modes", "bulk-modulus", "hysteresis", "bistability", "flip",
             "springback", "continuation")
#: Protocols whose result depends on which minimum is found: they relax with the gradient
#: flow unless ``[solver] method`` says otherwise.
FLOW_PROTOCOLS = ("shape", "springback", "hysteresis", "bistability", "flip")
#: Protocols announced by later issues: named, but rejected as not implemented yet.
FUTURE_PROTOCOLS = ()
#: Routes of the bulk-modulus protocol.
ROUTES = ("strain", "pressure", "both")
#: Goal surfaces of the shape protocol that exist.
SURFACES = ("cylinder", "sphere", "saddle")
BENDINGS = ("none", "paper", "dihedral")

_GRID = ("equilateral", "random", "puckered")
# key -> the variants it applies to (None: all). A key of another variant is an error.
_LATTICE_KEYS = {"type": None, "rows": _GRID, "cols": _GRID, "size": _GRID, "a": None,
                 "spread": ("random",), "seed": ("random",), "a_m": ("puckered",),
                 "a_l": ("puckered",), "rotate": ("puckered",), "file": ("mesh",),
                 "periodic": ("equilateral", "puckered"), "cells": ("equilateral", "puckered")}
_ENERGY_KEYS = {"k": None, "edge_springs": None, "bending": None, "C": ("paper",),
                "k_theta": ("dihedral",)}
_START_KEYS = {"noise": None, "seed": None}
_CONSTRAINT_KEYS = {"fixed": None, "lines": None, "planes": None, "prescribed": None}
_LOAD_KEYS = {"forces": None, "radial": None, "wall": None}
_SOLVER_KEYS = {"method": None, "backend": ("newton", "flow"), "gtol": None, "gtol_abs": None,
                "maxiter": None,
                "radius": ("newton",), "tol": ("flow",), "require_converged": None}
_PROTOCOL_KEYS = {"type": None, "surface": ("shape",), "eta": ("shape",), "fit": ("shape",),
                  "angle": ("shape", "springback"),
                  "curvature": ("shape",), "node": ("flip",),
                  "strengths": ("springback",), "return_tol": ("springback",),
                  "contact": ("springback",), "contact_range": ("springback",),
                  "nodes": ("continuation",), "direction": ("continuation",),
                  "ds": ("continuation",), "steps": ("continuation",),
                  "max_load": ("continuation",), "max_displacement": ("continuation",),
                  "relax": ("modes",), "rel_tol": ("modes",), "write_modes": ("modes",),
                  "max_modes": ("modes",), "rigid": ("modes",), "route": ("bulk-modulus",),
                  "max_strain": ("bulk-modulus",), "n_points": ("bulk-modulus",),
                  "tension_only": ("bulk-modulus",), "amplitude": ("hysteresis",),
                  "step": ("hysteresis",), "cycles": ("hysteresis",),
                  "tol": ("bistability", "flip"), "kick": ("bistability",),
                  "trials": ("bistability",), "seed": ("bistability",)}
_OUTPUT_KEYS = {"vtu": None, "png": None, "pvd": None}

K_THETA_DEFAULT = 1e-3
"""Default dihedral-hinge stiffness, in units of k a^2 (the default of :class:`Model`)."""
C_DEFAULT = 1.0 / 3000.0
"""Default paper-hinge constant, in units of k a^2."""


def _flow_default(name):
    from springfem.flow import flow

    return inspect.signature(flow).parameters[name].default


def _springback_default(name):
    """Default contact ``range`` or ``stiffness`` of the springback protocol."""
    from springfem.protocols import springback

    return {"range": springback.CONTACT_RANGE, "stiffness": springback.CONTACT_STIFFNESS}[name]


# --------------------------------------------------------------------------------------
# value checks: each returns the clean Python value or raises SceneError naming the key
# --------------------------------------------------------------------------------------


def _show(value):
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def _is_int(v):
    return isinstance(v, Integral) and not isinstance(v, bool)


def _is_real(v):
    return isinstance(v, Real) and not isinstance(v, bool)


def _integer(key, v, lo):
    if not _is_int(v) or v < lo:
        raise SceneError(key, f"expected an integer >= {lo}, got {_show(v)}")
    return int(v)


def _number(key, v, ok=None, want="a finite number"):
    """A finite real number (int or float, not bool) passing ``ok``, as float."""
    if not _is_real(v) or not math.isfinite(v) or (ok is not None and not ok(v)):
        raise SceneError(key, f"expected {want}, got {_show(v)}")
    return float(v)


def _positive(key, v):
    return _number(key, v, lambda x: x > 0, "a number > 0")


def _nonnegative(key, v):
    return _number(key, v, lambda x: x >= 0, "a number >= 0")


def _boolean(key, v):
    if not isinstance(v, bool):
        raise SceneError(key, f"expected true or false, got {_show(v)}")
    return v


def _suggest(word, choices):
    close = difflib.get_close_matches(str(word), [str(c) for c in choices], n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _choice(key, v, choices):
    if not isinstance(v, str) or v not in choices:
        hint = _suggest(v, choices) if isinstance(v, str) else ""
        listed = ", ".join(repr(c) for c in choices)
        raise SceneError(key, f"expected one of {listed}, got {_show(v)}{hint}")
    return v


def _string(key, v, suffix=None):
    if not isinstance(v, str) or not v:
        raise SceneError(key, f"expected a non-empty string, got {_show(v)}")
    if suffix and not v.lower().endswith(suffix):
        raise SceneError(key, f"expected a file name ending in {suffix!r}, got {_show(v)}")
    return v


def _vector(key, v, nonzero=False):
    v = v.tolist() if isinstance(v, np.ndarray) else v
    if (not isinstance(v, list | tuple) or len(v) != 3
            or not all(_is_real(c) and math.isfinite(c) for c in v)):
        raise SceneError(key, f"expected a list of 3 finite numbers, got {_show(v)}")
    if nonzero and not any(v):
        raise SceneError(key, "must not be the zero vector")
    return [float(c) for c in v]


def _node(key, v, n):
    if not _is_int(v) or not 0 <= v < n:
        raise SceneError(key, f"expected a node index in [0, {n}) (the lattice has {n} nodes), "
                              f"got {_show(v)}")
    return int(v)


def _node_list(key, v, n, allow_all=False):
    if allow_all and v == "all":
        return "all"
    want = '"all" or a non-empty list of node indices' if allow_all else "a list of node indices"
    v = v.tolist() if isinstance(v, np.ndarray) else v
    if not isinstance(v, list | tuple) or (allow_all and not v):
        raise SceneError(key, f"expected {want}, got {_show(v)}")
    nodes = [_node(f"{key}[{j}]", i, n) for j, i in enumerate(v)]
    dup = sorted({i for i in nodes if nodes.count(i) > 1})
    if dup:
        raise SceneError(key, f"node {dup[0]} is listed more than once")
    return nodes


# --------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------


def _table(where, v):
    if not isinstance(v, Mapping):
        raise SceneError(where, f"expected a table, got {_show(v)}")
    for key in v:
        if not isinstance(key, str):
            raise SceneError(where, f"keys must be strings, got {_show(key)}")
    return v


def _check_keys(where, table, known, variant=None, what="type"):
    """Reject unknown keys (with a suggestion) and keys of another variant."""
    sep = "." if " " in where else " "  # "[lattice] rows", "[loads] radial.axis"
    for key in table:
        if key not in known:
            hint = _suggest(key, known) or f" (known keys: {', '.join(known)})"
            raise SceneError(f"{where}{sep}{key}", f"unknown key{hint}")
    for key, kinds in known.items():
        if key in table and kinds is not None and variant not in kinds:
            which = " or ".join(repr(k) for k in kinds)
            raise SceneError(f"{where}{sep}{key}", f"applies only to {what} {which}, "
                                               f"not {variant!r}")


def _resolve_protocol(t):
    where = "[protocol]"
    typ = t.get("type", "relax")
    if isinstance(typ, str) and typ in FUTURE_PROTOCOLS:
        raise SceneError(f"{where} type", f"protocol {typ!r} is not implemented yet "
                                          f"(available: {', '.join(PROTOCOLS)})")
    typ = _choice(f"{where} type", typ, PROTOCOLS)
    _check_keys(where, t, _PROTOCOL_KEYS, typ, "protocol type")
    out = {"type": typ}
    if typ == "shape":
        surface = t.get("surface", "cylinder")
        if not isinstance(surface, str) or not surface:
            raise SceneError(f"{where} surface", f"expected a string, got {_show(surface)}")
        if surface not in SURFACES:
            exists = ", ".join(map(repr, SURFACES))
            raise SceneError(f"{where} surface", f"goal surface {surface!r} is not implemented "
                                                 f"yet: the goal surfaces are {exists}")
        out["surface"] = surface
        if surface == "cylinder":
            if "curvature" in t:
                raise SceneError(f"{where} curvature", "the cylinder is set by angle (its radius "
                                                       "follows from the sheet's width)")
            out["angle"] = _number(f"{where} angle", t.get("angle", 1.5 * math.pi),
                                   lambda x: 0 < x <= 2 * math.pi,
                                   "an angle in (0, 2 pi] (radians)")
        else:
            if "angle" in t:
                raise SceneError(f"{where} angle", f"applies only to surface 'cylinder', not "
                                                   f"{surface!r} (give curvature)")
            if "curvature" not in t:
                raise SceneError(f"{where} curvature", f"missing: surface {surface!r} needs a "
                                                       "curvature (sphere: 1 / R; saddle: c in "
                                                       "z = c (x^2 - y^2))")
            out["curvature"] = _positive(f"{where} curvature", t["curvature"])
        out.update(_resolve_eta(where, t, surface))
    elif typ == "modes":
        out.update(_resolve_modes(where, t))
    elif typ == "bulk-modulus":
        out.update(_resolve_bulk_modulus(where, t))
    elif typ == "springback":
        out["angle"] = _number(f"{where} angle", t.get("angle", 1.9 * math.pi),
                               lambda x: 0 < x <= 2 * math.pi, "an angle in (0, 2 pi] (radians)")
        strengths = t.get("strengths", [1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1])
        if (not isinstance(strengths, list | tuple) or not strengths
                or not all(_is_real(v) and math.isfinite(v) and v > 0 for v in strengths)
                or any(b <= a for a, b in zip(strengths, strengths[1:]))):
            raise SceneError(f"{where} strengths", "expected a non-empty increasing list of "
                                                   f"positive numbers, got {_show(strengths)}")
        out["strengths"] = [float(v) for v in strengths]
        out["return_tol"] = _positive(f"{where} return_tol", t.get("return_tol", 1e-3))
        out["contact"] = _boolean(f"{where} contact", t.get("contact", True))
        out["contact_range"] = _positive(f"{where} contact_range",
                                         t.get("contact_range", _springback_default("range")))
    elif typ == "continuation":
        if "nodes" not in t:
            raise SceneError(f"{where} nodes", "missing: the loaded nodes")
        out["nodes"] = t["nodes"]  # checked against the lattice size in load_scene
        out["direction"] = _vector(f"{where} direction", t.get("direction", [0.0, 0.0, -1.0]),
                                   nonzero=True)
        out["ds"] = _positive(f"{where} ds", t.get("ds", 0.05))
        out["steps"] = _integer(f"{where} steps", t.get("steps", 200), 1)
        for key in ("max_load", "max_displacement"):
            out[key] = None if t.get(key) is None else _positive(f"{where} {key}", t[key])
    elif typ == "hysteresis":
        out.update(amplitude=_positive(f"{where} amplitude", t.get("amplitude", 3.0)),
                   step=_positive(f"{where} step", t.get("step", 0.25)),
                   cycles=_integer(f"{where} cycles", t.get("cycles", 4), 1))
    elif typ == "flip":
        out.update(node=t.get("node"),  # None: automatic; checked against the lattice later
                   tol=_positive(f"{where} tol", t.get("tol", 0.05)))
    elif typ == "bistability":
        out.update(tol=_positive(f"{where} tol", t.get("tol", 0.05)),
                   kick=_positive(f"{where} kick", t.get("kick", 0.3)),
                   trials=_integer(f"{where} trials", t.get("trials", 30), 1),
                   seed=_integer(f"{where} seed", t.get("seed", 0), 0))
    return out


def _resolve_eta(where, t, surface):
    """``eta`` and ``fit`` of the shape protocol (the non-defaults for the cylinder only)."""
    from springfem.geometry import ETA_DISTANCES, ETA_FITS

    out = {"eta": _choice(f"{where} eta", t.get("eta", "nearest"), ETA_DISTANCES),
           "fit": _choice(f"{where} fit", t.get("fit", "least-squares"), ETA_FITS)}
    for key, default in (("eta", "nearest"), ("fit", "least-squares")):
        if surface != "cylinder" and out[key] != default:
            raise SceneError(f"{where} {key}", f"{out[key]!r} is implemented for the cylinder "
                                               f"only; surface {surface!r} takes {default!r}")
    return out


def _resolve_bulk_modulus(where, t):
    """Keys of the bulk-modulus protocol (periodic cells)."""
    tension_only = _boolean(f"{where} tension_only", t.get("tension_only", True))
    return {"route": _choice(f"{where} route", t.get("route", "both"), ROUTES),
            "max_strain": _number(f"{where} max_strain", t.get("max_strain", 3e-3),
                                  lambda x: 0 < x < 0.1, "a strain in (0, 0.1)"),
            # a cubic through the stretched states needs 4 points, a quadratic 3
            "n_points": _integer(f"{where} n_points", t.get("n_points", 7), 3 + tension_only),
            "tension_only": tension_only}


def _resolve_modes(where, t):
    """Keys of the modes protocol (floppy modes at the relaxed sheet)."""
    return {"relax": _boolean(f"{where} relax", t.get("relax", True)),
            "rel_tol": _number(f"{where} rel_tol", t.get("rel_tol", 1e-8),
                               lambda x: 0 < x < 1, "a number in (0, 1)"),
            "write_modes": _boolean(f"{where} write_modes", t.get("write_modes", False)),
            "max_modes": _integer(f"{where} max_modes", t.get("max_modes", 10), 0),
            "rigid": _choice(f"{where} rigid", t.get("rigid", "remove"), ("remove", "include"))}


def _resolve_lattice(t, base_dir):
    where = "[lattice]"
    typ = _choice(f"{where} type", t.get("type", "random"), LATTICE_TYPES)
    _check_keys(where, t, _LATTICE_KEYS, typ)
    out = {"type": typ}
    periodic = _boolean(f"{where} periodic", t.get("periodic", False))
    if periodic:
        out["periodic"] = True
        for key in ("rows", "cols", "size"):
            if key in t:
                raise SceneError(f"{where} {key}", "a periodic lattice has no rows or cols: "
                                                  "give cells = [n1, n2] (cells per side)")
        cells = t.get("cells", [1, 1])
        if (not isinstance(cells, list | tuple) or len(cells) != 2
                or not all(_is_int(c) and c >= 1 for c in cells)):
            raise SceneError(f"{where} cells", f"expected two integers >= 1, got {_show(cells)}")
        out["cells"] = [int(c) for c in cells]
    elif "cells" in t:
        raise SceneError(f"{where} cells", "applies only to a periodic lattice (periodic = true)")
    elif typ != "mesh":
        if "size" in t:  # shorthand: rows = cols = size
            both = [key for key in ("rows", "cols") if key in t]
            if both:
                raise SceneError(f"{where} size", f"give either size or {' and '.join(both)}, "
                                                  "not both (size = n means rows = cols = n)")
            size = _integer(f"{where} size", t["size"], 2)
            t = {**t, "rows": size, "cols": size}
        out["rows"] = _integer(f"{where} rows", t.get("rows", 8), 2)
        out["cols"] = _integer(f"{where} cols", t.get("cols", 8), 2)
    out["a"] = None if typ == "mesh" and "a" not in t else _positive(f"{where} a", t.get("a", 1.0))
    if typ == "random":
        out["spread"] = _number(f"{where} spread", t.get("spread", 0.1),
                                lambda x: 0 <= x < 2, "a number in [0, 2)")
        out["seed"] = _integer(f"{where} seed", t.get("seed", 0), 0)
    elif typ == "puckered":
        out["a_m"] = _positive(f"{where} a_m", t.get("a_m", 1.05))
        out["a_l"] = _positive(f"{where} a_l", t.get("a_l", 1.15))
        out["rotate"] = _boolean(f"{where} rotate", t.get("rotate", True))
    elif typ == "mesh":
        if "file" not in t:
            raise SceneError(f"{where} file", "missing: type 'mesh' needs a mesh file")
        path = Path(_string(f"{where} file", t["file"])).expanduser()
        path = (path if path.is_absolute() else Path(base_dir) / path).resolve()
        if not path.is_file():
            raise SceneError(f"{where} file", f"mesh file not found: {path}")
        out["file"] = str(path)
    return out


def _resolve_energy(t, a):
    where = "[energy]"
    bending = _choice(f"{where} bending", t.get("bending", "none"), BENDINGS)
    _check_keys(where, t, _ENERGY_KEYS, bending, "bending")
    k = _positive(f"{where} k", t.get("k", 1.0))
    ratio = _nonnegative(f"{where} edge_springs", t.get("edge_springs", 0.0))
    out = {"k": k, "edge_springs": ratio, "bending": bending}
    if bending == "paper":
        out["C"] = _positive(f"{where} C", t.get("C", C_DEFAULT * k * a**2))
    elif bending == "dihedral":
        out["k_theta"] = _positive(f"{where} k_theta", t.get("k_theta", K_THETA_DEFAULT * k * a**2))
    return out


def _resolve_start(t):
    _check_keys("[start]", t, _START_KEYS)
    return {"noise": _nonnegative("[start] noise", t.get("noise", 1e-3)),
            "seed": _integer("[start] seed", t.get("seed", 0), 0)}


def _resolve_solver(t, protocol, n_nodes):
    where = "[solver]"
    method = _choice(f"{where} method",
                     t.get("method", "flow" if protocol in FLOW_PROTOCOLS else "newton"), METHODS)
    _check_keys(where, t, _SOLVER_KEYS, method, "method")
    out = {"method": method}
    if method in ("newton", "flow"):
        backend = t.get("backend")
        if backend is None:
            backend = linalg.default_backend(3 * n_nodes)
        out["backend"] = _check_backend(f"{where} backend", backend)
    out["gtol"] = _positive(f"{where} gtol", t.get("gtol", GTOL))
    # an absolute tolerance (energy / length) instead of gtol (units of k a)
    out["gtol_abs"] = (None if t.get("gtol_abs") is None
                       else _positive(f"{where} gtol_abs", t["gtol_abs"]))
    out["maxiter"] = _integer(f"{where} maxiter", t.get("maxiter", MAXITER[method]), 0)
    if method == "newton":
        r = t.get("radius")
        out["radius"] = None if r is None else _positive(f"{where} radius", r)
    elif method == "flow":
        # tol (step-doubling error per step, relative) keeps the default of springfem.flow
        out["tol"] = _nonnegative(f"{where} tol", t.get("tol", _flow_default("tol")))
    out["require_converged"] = _boolean(f"{where} require_converged",
                                        t.get("require_converged", False))
    return out


def _check_backend(key, backend):
    backend = _choice(key, backend, linalg.BACKENDS)
    if backend == "cholmod" and not linalg.have_cholmod():
        raise SceneError(key, "'cholmod' needs scikit-sparse, which is not installed "
                              "(use 'scipy' or 'krylov')")
    if backend == "krylov" and importlib.util.find_spec("springfem.krylov") is None:
        raise SceneError(key, "'krylov' is not available in this installation")
    return backend


def _records(where, v, n, vec_key, nonzero):
    """A list of tables ``{node = i, <vec_key> = [x, y, z]}``."""
    if not isinstance(v, list | tuple):
        raise SceneError(where, f"expected a list of tables {{node = i, {vec_key} = [x, y, z]}}, "
                                f"got {_show(v)}")
    out = []
    for j, rec in enumerate(v):
        key = f"{where}[{j}]"
        rec = _table(key, rec)
        _check_keys(key, rec, {"node": None, vec_key: None})
        for field in ("node", vec_key):
            if field not in rec:
                raise SceneError(f"{key}.{field}", "missing (required)")
        out.append({"node": _node(f"{key}.node", rec["node"], n),
                    vec_key: _vector(f"{key}.{vec_key}", rec[vec_key], nonzero)})
    return out


def _resolve_constraints(t, n):
    where = "[constraints]"
    _check_keys(where, t, _CONSTRAINT_KEYS)
    out = {"fixed": _node_list(f"{where} fixed", t.get("fixed", []), n)}
    for name, vec_key, nonzero in (("lines", "direction", True), ("planes", "normal", True),
                                   ("prescribed", "position", False)):
        out[name] = _records(f"{where} {name}", t.get(name, []), n, vec_key, nonzero)
    owner = {}
    for name in _CONSTRAINT_KEYS:
        for item in out[name]:
            i = item if name == "fixed" else item["node"]
            if i in owner:
                how = "twice" if owner[i] == name else f"in both {owner[i]} and {name}"
                raise SceneError(f"{where} {name}", f"node {i} is constrained {how}: a node "
                                                    "takes at most one constraint")
            owner[i] = name
    return out


def _potential(where, t, n, radial):
    """A ``radial`` or ``wall`` table: strength (required), geometry vectors, nodes."""
    t = _table(where, t)
    vectors = ({"point": [0.0, 0.0, 0.0], "axis": [1.0, 0.0, 0.0]} if radial
               else {"point": [0.0, 0.0, 0.0], "normal": [0.0, 0.0, 1.0]})
    known = {"strength": None, **({"radius": None} if radial else {}), **dict.fromkeys(vectors),
             "nodes": None}
    _check_keys(where, t, known)
    if "strength" not in t:
        raise SceneError(f"{where}.strength", "missing (required)")
    # a radial pull of strength 0 is a valid first step of a ramp; a wall needs s > 0
    out = {"strength": (_nonnegative if radial else _positive)(f"{where}.strength", t["strength"])}
    if radial:
        out["radius"] = _nonnegative(f"{where}.radius", t.get("radius", 0.0))
    for name, default in vectors.items():
        out[name] = _vector(f"{where}.{name}", t.get(name, default), nonzero=name != "point")
    out["nodes"] = _node_list(f"{where}.nodes", t.get("nodes", "all"), n, allow_all=True)
    return out


def _resolve_loads(t, n):
    where = "[loads]"
    _check_keys(where, t, _LOAD_KEYS)
    out = {"forces": _records(f"{where} forces", t.get("forces", []), n, "force", False),
           "radial": None, "wall": None}
    if t.get("radial") is not None:
        out["radial"] = _potential(f"{where} radial", t["radial"], n, radial=True)
    if t.get("wall") is not None:
        out["wall"] = _potential(f"{where} wall", t["wall"], n, radial=False)
    return out


def _resolve_output(t):
    _check_keys("[output]", t, _OUTPUT_KEYS)
    out = {name: None if t.get(name) is None else _string(f"[output] {name}", t[name], f".{name}")
           for name in _OUTPUT_KEYS}
    for name, v in out.items():
        if v is not None and (Path(v).is_absolute() or ".." in Path(v).parts):
            raise SceneError(f"[output] {name}", f"{v!r} leaves the output folder (--out): "
                                                 "give a relative path without '..'")
    return out


def _check_combination(s):
    """Cross-table rules: what the shape protocol and the edge-spring reference support."""
    shape = s["protocol"]["type"] in ("shape", "springback")
    if shape:
        if s["lattice"]["type"] == "mesh":
            raise SceneError("[lattice] type", "protocol 'shape' needs a builder lattice "
                                               "(equilateral, random or puckered), not 'mesh'")
        for name in ("constraints", "loads"):
            if any(v for v in s[name].values()):
                raise SceneError(f"[{name}]", f"protocol 'shape' takes no {name}: remove them "
                                              "or use [protocol] type = 'relax'")
    periodic = s["lattice"].get("periodic", False)
    bulk = s["protocol"]["type"] == "bulk-modulus"
    if periodic != bulk:
        raise SceneError("[lattice] periodic" if periodic else "[protocol] type",
                         "a periodic lattice runs only the 'bulk-modulus' protocol, and that "
                         "protocol needs [lattice] periodic = true")
    if bulk:
        if s["energy"]["edge_springs"] > 0:
            raise SceneError("[energy] edge_springs", "a periodic cell has no edge")
        for name in ("constraints", "loads", "output"):
            if any(v for v in s[name].values()):
                raise SceneError(f"[{name}]", f"protocol 'bulk-modulus' takes no {name}")
    typ = s["protocol"]["type"]
    if typ in ("hysteresis", "bistability", "flip") and any(s["constraints"].values()):
        raise SceneError("[constraints]", f"protocol {typ!r} sets its own constraints")
    series = ("hysteresis", "springback", "continuation")
    if s["output"]["pvd"] is not None and typ not in series:
        raise SceneError("[output] pvd", "a PVD series is written only by the protocols "
                                         + ", ".join(map(repr, series)))
    if s["protocol"]["type"] == "modes" and any(s["constraints"].values()):
        raise SceneError("[constraints]", "protocol 'modes' analyses the free sheet and takes "
                                          "no constraints (loads are allowed)")


def load_scene(scene, *, base_dir=None):
    """Validate a scene and fill in every default.

    Parameters
    ----------
    scene : str, path-like or mapping
        A TOML file, or the same structure as a dict (a resolved scene is accepted too:
        resolving is idempotent).
    base_dir : path-like, optional
        Folder that relative mesh paths are relative to. Default: the scene file's folder,
        or the current directory for a dict.

    Returns
    -------
    dict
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
    if isinstance(scene, Mapping):
        raw, base = scene, Path.cwd() if base_dir is None else Path(base_dir)
    else:
        raw, path = _read_toml(scene)
        base = path.parent if base_dir is None else Path(base_dir)
    raw = _table("scene", raw)
    for name in raw:
        if name not in TABLES:
            close = difflib.get_close_matches(str(name), TABLES, n=1, cutoff=0.6)
            hint = f"did you mean [{close[0]}]?" if close else f"tables: {', '.join(TABLES)}"
            raise SceneError(f"[{name}]", f"unknown table ({hint})")
    t = {name: _table(f"[{name}]", raw.get(name, {})) for name in TABLES}
    s = {"protocol": _resolve_protocol(t["protocol"])}
    s["lattice"] = _resolve_lattice(t["lattice"], base)
    if s["lattice"]["type"] == "mesh":
        lat = _mesh_lattice(s["lattice"], 1.0)
        s["lattice"]["a"] = float(lat.a)
        n_nodes = lat.n_nodes
    elif s["lattice"].get("periodic"):
        lat = s["lattice"]
        per_cell = 1 if lat["type"] == "equilateral" else 6 if lat["rotate"] else 3
        n_nodes = per_cell * lat["cells"][0] * lat["cells"][1]
    else:
        n_nodes = s["lattice"]["rows"] * s["lattice"]["cols"]
    if s["protocol"]["type"] == "continuation":
        s["protocol"]["nodes"] = _node_list("[protocol] nodes", s["protocol"]["nodes"], n_nodes)
    if s["protocol"]["type"] == "flip" and s["protocol"]["node"] is not None:
        s["protocol"]["node"] = _node("[protocol] node", s["protocol"]["node"], n_nodes)
    s["energy"] = _resolve_energy(t["energy"], s["lattice"]["a"])
    s["start"] = _resolve_start(t["start"])
    s["constraints"] = _resolve_constraints(t["constraints"], n_nodes)
    s["loads"] = _resolve_loads(t["loads"], n_nodes)
    s["solver"] = _resolve_solver(t["solver"], s["protocol"]["type"], n_nodes)
    s["output"] = _resolve_output(t["output"])
    _check_combination(s)
    return {name: s[name] for name in TABLES}


def _read_toml(path):
    path = Path(os.fspath(path))
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SceneError(str(path), "scene file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise SceneError(str(path), f"cannot read the scene file ({err})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SceneError(str(path), f"TOML syntax error: {err}") from None
    if not data:
        raise SceneError(str(path), "the scene file is empty (no tables): give at least a "
                                    "[lattice] table (docs/scenes.md)")
    return data, path


# --------------------------------------------------------------------------------------
# building
# --------------------------------------------------------------------------------------


def _mesh_lattice(spec, k):
    """The lattice of a mesh file, stiffnesses scaled by k (also a file's own stiffnesses)."""
    path = spec["file"]
    try:
        # meshio prints failed format guesses to stdout (keep stdout clean for --json) and
        # calls sys.exit(1) when no reader works
        with contextlib.redirect_stdout(sys.stderr):
            lat = lattices.from_mesh(path, a=spec.get("a"))
    except (Exception, SystemExit) as err:  # meshio's ReadError, lattices' ValueError
        why = "meshio cannot read it" if isinstance(err, SystemExit) else (
            f"{type(err).__name__}: {err}")
        raise SceneError("[lattice] file", f"cannot use mesh {path}: {why}") from None
    if k != 1.0:
        lat = lattices.Lattice(lat.points, lat.triangles, lat.springs, lat.rest_length,
                               lat.stiffness * k, lat.spring_kind, lat.point_data, a=lat.a)
    return lat


def _lattice(s):
    spec, k = s["lattice"], s["energy"]["k"]
    typ = spec["type"]
    if typ == "mesh":
        return _mesh_lattice(spec, k)
    rows, cols, a = spec["rows"], spec["cols"], spec["a"]
    if typ == "equilateral":
        return lattices.equilateral(rows, cols, a=a, k=k)
    if typ == "random":
        return lattices.random(rows, cols, spread=spec["spread"], seed=spec["seed"], a=a, k=k)
    return lattices.puckered(rows, cols, a_m=spec["a_m"], a_l=spec["a_l"],
                             rotate=spec["rotate"], a=a, k=k)


def build_lattice(scene):
    """The lattice a scene declares, stiffnesses scaled by ``[energy] k``.

    Edge springs are not included: their rest lengths need the relaxed sheet, so
    :func:`build` adds them.
    """
    return _lattice(load_scene(scene))


def _relax_options(solver, callback=None):
    """Keyword arguments of :func:`springfem.relax` for a resolved ``[solver]`` table."""
    opts = {"method": solver["method"], "gtol": solver["gtol"], "maxiter": solver["maxiter"]}
    if solver.get("gtol_abs") is not None:
        opts["gtol_abs"] = solver["gtol_abs"]
    if "backend" in solver:
        opts["backend"] = solver["backend"]
    if solver.get("radius") is not None:
        opts["radius"] = solver["radius"]
    if "tol" in solver:
        opts["tol"] = solver["tol"]
    if callback is not None:
        opts["callback"] = callback
    return opts


def _tolerances(solver):
    """The convergence tolerances of a resolved ``[solver]`` table, as relax takes them."""
    opts = {"gtol": solver["gtol"]}
    if solver.get("gtol_abs") is not None:
        opts["gtol_abs"] = solver["gtol_abs"]
    return opts


def _bending(energy):
    """(bending, C, k_theta) arguments of :class:`Model`."""
    bending = None if energy["bending"] == "none" else energy["bending"]
    return bending, energy.get("C"), energy.get("k_theta")


def _load_terms(loads, n):
    from springfem import potentials

    terms = []
    if loads["forces"]:
        terms.append(potentials.point_forces([f["node"] for f in loads["forces"]],
                                             [f["force"] for f in loads["forces"]]))
    for name in ("radial", "wall"):
        spec = loads[name]
        if spec is None:
            continue
        nodes = np.arange(n) if spec["nodes"] == "all" else spec["nodes"]
        kw = {key: v for key, v in spec.items() if key not in ("strength", "nodes")}
        terms.append(getattr(potentials, name)(nodes, spec["strength"], **kw))
    return terms


def _constraints(spec):
    if not any(spec.values()):
        return None
    return Constraints(
        fixed=spec["fixed"],
        lines={r["node"]: r["direction"] for r in spec["lines"]},
        planes={r["node"]: r["normal"] for r in spec["planes"]},
        prescribed={r["node"]: r["position"] for r in spec["prescribed"]},
    )


def _build(s, callback=None):
    """(lattice, model, constraints, x0, reference RelaxResult or None) of a resolved scene."""
    from springfem.protocols.shape import flat_start, relaxed_flat

    lat = _lattice(s)
    e, start = s["energy"], s["start"]
    bending, C, k_theta = _bending(e)
    reference = None
    if e["edge_springs"] > 0:
        # rest lengths of the edge springs from the sheet relaxed without them
        # (free: no constraints, no loads), which is then the start of the scene's run.
        lat, _, reference = relaxed_flat(
            lat, bending=bending, C=C, k_theta=k_theta, edge_springs=e["edge_springs"],
            noise=start["noise"],
            seed=start["seed"], relax_options=_relax_options(s["solver"], callback))
        x0 = reference.x
    else:
        x0 = flat_start(lat, start["noise"], start["seed"])
    model = Model(lat, bending, C=C, k_theta=k_theta, terms=_load_terms(s["loads"], lat.n_nodes))
    return lat, model, _constraints(s["constraints"]), x0, reference


def build(scene):
    """Everything :func:`springfem.relax` needs to run a scene's relaxation.

    Parameters
    ----------
    scene : path, mapping or resolved scene

    Returns
    -------
    lattice : Lattice
        With edge springs when ``[energy] edge_springs > 0``.
    model : Model
        Springs, the declared bending and the declared loads.
    constraints : Constraints or None
    x0 : ndarray, shape (N, 3)
        The start: the flat sheet plus ``[start]`` noise, or, with edge springs, that sheet
        relaxed without them (this relaxation runs here, with the scene's solver).

    Examples
    --------
    >>> import springfem
    >>> lat, model, cons, x0 = build({"lattice": {"type": "random", "rows": 4, "cols": 4}})
    >>> springfem.relax(model, x0, constraints=cons).converged
    True
    """
    return _build(load_scene(scene))[:4]


# --------------------------------------------------------------------------------------
# running
# --------------------------------------------------------------------------------------


def _summary_of(res):
    return {"energy": float(res.energy), "grad_norm": float(res.grad_norm), "nit": int(res.nit),
            "nfactor": int(res.get("nfactor", 0)), "converged": bool(res.converged),
            "status": int(res.status), "message": str(res.message), "method": str(res.method),
            "backend": None if res.get("backend") is None else str(res.backend)}


def _run_relax(s, callback):
    lat, model, cons, x0, reference = _build(s, callback)
    res = relax(model, x0, constraints=cons, **_relax_options(s["solver"], callback))
    out = _summary_of(res)
    if reference is not None:
        out.update(reference_energy=float(reference.energy),
                   reference_converged=bool(reference.converged))
    return out, lat, model, res.x


def _shaped(s, opts):
    """The shape protocol on the scene's lattice onto the ``[protocol]`` goal
    (springback: the cylinder of ``[protocol] angle``)."""
    from springfem.protocols.shape import GoalError, shape

    p = s["protocol"]
    bending, C, k_theta = _bending(s["energy"])
    try:
        return shape(_lattice(s), angle=p.get("angle"), surface=p.get("surface", "cylinder"),
                     curvature=p.get("curvature"), eta_distance=p.get("eta", "nearest"),
                     eta_fit=p.get("fit", "least-squares"), bending=bending, C=C, k_theta=k_theta,
                     edge_springs=s["energy"]["edge_springs"], noise=s["start"]["noise"],
                     seed=s["start"]["seed"], **opts)
    except GoalError as err:  # e.g. a sphere cap beyond a hemisphere for this sheet
        raise SceneError(f"[protocol] {err.parameter}", str(err).split(": ", 1)[1]) from None


def _run_shape(s, callback):
    p = s["protocol"]
    r = _shaped(s, _relax_options(s["solver"], callback))
    flat, shaped = r["flat"], r["shaped"]
    out = _summary_of(shaped if flat.converged else flat)
    fit = {k: [float(c) for c in v] for k, v in r["fit_curvatures"].items()}
    out.update(energy=float(r["energy"]), grad_norm=float(r["grad_norm"]), nit=int(r["nit"]),
               nfactor=int(flat.get("nfactor", 0) + shaped.get("nfactor", 0)),
               converged=bool(r["converged"]), eta=float(r["eta"]),
               eta_distance=r["eta_distance"], eta_fit=r["eta_fit"],
               R=None if r["R"] is None else float(r["R"]),
               angle=None if r["angle"] is None else float(r["angle"]), surface=p["surface"],
               curvature=float(r["curvature"]), energy_flat=float(r["energy_flat"]),
               fit_curvatures=fit["shaped"], fit_curvatures_flat=fit["flat"],
               fit_curvatures_goal=fit["goal"], self_intersecting=bool(r["self_intersecting"]))
    return out, r["lattice"], r["model"], r["x"]


def _flip_node(lat, x, node):
    """``[protocol] node``, or the interior apex (any interior node for a lattice without
    apexes) nearest the middle of the sheet; SceneError for a node that is not interior."""
    from springfem.protocols.bistability import interior_rings

    interior = interior_rings(lat)[:, 0] >= 0
    if node is not None:
        if not interior[node]:
            raise SceneError("[protocol] node", f"node {node} is not an interior node (six "
                                                "neighbours): only those can be flipped")
        return node
    pick = interior & np.asarray(lat.point_data.get("apex", interior), dtype=bool)
    if not pick.any():
        raise SceneError("[protocol] node", "the sheet has no interior node to flip")
    middle = 0.5 * (x.max(axis=0) + x.min(axis=0))
    cand = np.flatnonzero(pick)
    return int(cand[np.argmin(np.linalg.norm(x[cand, :2] - middle[:2], axis=1))])


def _run_flip(s, callback):
    """Relax the sheet, flip one apex (docs/model.md), relax, report what changed."""
    from springfem import geometry
    from springfem.protocols.bistability import flip

    out, lat, model, x = _run_relax(s, callback)
    p = s["protocol"]
    node = _flip_node(lat, lat.points, p["node"])
    opts = _relax_options(s["solver"], callback)
    opts.pop("tol", None)  # the flow's step tolerance: flip's own tol is the flip threshold
    r = flip(model, x, node, tol=p["tol"], method=opts.pop("method"), n_top=10,
             callback=opts.pop("callback", None), **opts)
    k0, k1 = (geometry.quadric_curvatures(y)[0] for y in (x, r["x"]))
    out.update(node=node, flipped=bool(r["flipped"]), node_displacement=r["node_displacement"],
               energy_before=r["energy_before"], energy_after=r["energy_after"],
               rmsd=r["rmsd"], moved_most=[int(i) for i in r["moved_most"]],
               moved_most_distance=[float(r["displacement"][i]) for i in r["moved_most"]],
               fit_curvatures_before=k0.tolist(), fit_curvatures_after=k1.tolist(),
               total_deficit_change=r["total_deficit_change"],
               mean_curvature_change_total=r["mean_curvature_change_total"],
               mean_curvature_change_rms=r["mean_curvature_change_rms"],
               converged=bool(out["converged"] and r["converged"]))
    point_data = {"flip_displacement": r["x"] - x, "flip_distance": r["displacement"],
                  "mean_curvature_change": r["mean_curvature_change"]}
    return out, lat, model, r["x"], point_data


def _run_modes(s, callback):
    from springfem.modes import floppiness_by_class, floppy_modes, self_stress_count

    p = s["protocol"]
    if p["relax"]:
        out, lat, model, x = _run_relax(s, callback)
    else:
        lat, model, _, x, _ = _build(s, callback)
        energy, g = model.evaluate(x, 1)[:2]
        grad_norm = float(np.max(np.abs(g))) if len(g) else 0.0
        converged = grad_norm <= absolute_gtol(model, s["solver"]["gtol"],
                                               s["solver"].get("gtol_abs"))
        out = {"energy": float(energy), "grad_norm": grad_norm, "nit": 0, "nfactor": 0,
               "converged": converged, "status": 0 if converged else 1,
               "message": "not relaxed ([protocol] relax = false)", "method": "none",
               "backend": None}
    r = floppy_modes(model, x, rel_tol=p["rel_tol"])
    n_ss = self_stress_count(lat, x, rel_tol=p["rel_tol"])
    out.update(relaxed=p["relax"], n_zero=r.n_zero, n_negative=r.n_negative,
               n_rigid=r.n_rigid, n_floppy=r.n_floppy, n_self_stress=n_ss, gap=r.gap,
               threshold=r.threshold, lambda_max=r.lambda_max,
               maxwell_floppy=3 * lat.n_nodes - lat.n_springs - 6 + n_ss,
               modes_method=r.method, rigid=p["rigid"],
               floppiness_by_class=floppiness_by_class(r.reading(p["rigid"]), lat))
    point_data = {"floppiness": r.reading(p["rigid"]), "floppiness_floppy": r.floppiness,
                  "floppiness_null": r.floppiness_null}
    if p["write_modes"]:
        for j in range(min(r.n_floppy, p["max_modes"])):
            point_data[f"mode_{j}"] = r.modes[:, j].reshape(-1, 3)
    return out, lat, model, x, point_data


def _run_springback(s, callback, out_dir, checkpoint=None):
    from springfem.protocols.springback import springback

    p, pvd = s["protocol"], s["output"]["pvd"]
    opts = _relax_options(s["solver"], callback)
    r = _shaped(s, opts)
    method = opts.pop("method")
    sb = springback(r["model"], r["x"], strengths=p["strengths"], return_tol=p["return_tol"],
                    contact=p["contact"], contact_range=p["contact_range"], method=method,
                    callback=opts.pop("callback", None), checkpoint=checkpoint, **opts)
    out = _summary_of(r["shaped"])
    # every relaxation: the flat and shaped ones, then two per squeeze step
    nit = r["flat"].nit + r["shaped"].nit + sum(st.get("nit", 0) for st in sb["steps"])
    out.update(eta=float(r["eta"]), R=float(r["R"]), max_recovered=float(sb["max_recovered"]),
               nit=int(nit),
               ipr=None if sb["ipr"] is None else float(sb["ipr"]), steps=sb["steps"],
               moved_most=[int(i) for i in sb["moved_most"]],
               self_intersecting=bool(sb["self_intersecting"]), contact=sb["contact"],
               converged=bool(r["converged"] and all(st["converged"] for st in sb["steps"])))
    if pvd is not None:
        # squeezed and released states alternate: the strength repeats, so the PVD time is
        # the state's index and each frame names its strength and state in field data
        frames = [{"x": xk, "field_data": {"strength": st["strength"], "released": state}}
                  for st, pair in zip(sb["steps"], zip(sb["states"][::2], sb["states"][1::2]))
                  for state, xk in zip((False, True), pair)]
        out["_series"] = {"path": out_dir / pvd, "frames": frames, "reference": r["x"]}
    x = r["x"] if sb["x_released"] is None else sb["x_released"]
    return out, r["lattice"], r["model"], x


def _run_continuation(s, callback, out_dir, checkpoint=None):
    from springfem.protocols.continuation import continuation

    out, lat, model, x = _run_relax(s, callback)
    p, pvd = s["protocol"], s["output"]["pvd"]
    r = continuation(model, x, p["nodes"], p["direction"], constraints=_constraints(
        s["constraints"]), ds=p["ds"], steps=p["steps"], max_load=p["max_load"],
        max_displacement=p["max_displacement"],
        tol=max(absolute_gtol(model, s["solver"]["gtol"], s["solver"].get("gtol_abs")),
                1e-12 * force_unit(model)),
        callback=callback, checkpoint=checkpoint)
    out.update(load=r["load"].tolist(), displacement=r["displacement"].tolist(),
               lowest_eigenvalue=r["lowest_eigenvalue"].tolist(),
               limit_points=r["limit_points"].tolist(), limit_loads=r["limit_loads"].tolist(),
               converged=bool(out["converged"] and r["converged"]), n_steps=len(r["load"]))
    if pvd is not None:
        f = np.zeros((lat.n_nodes, 3))
        f[p["nodes"]] = p["direction"]
        frames = [{"x": xk, "point_data": {"applied_force": lam * f},
                   "field_data": {"load": float(lam), "arc_length": float(sk)}}
                  for lam, sk, xk in zip(r["load"], r["arc_length"], r["x"])]
        # PVD time: the arc length of the path (monotonic, unlike the load)
        out["_series"] = {"path": out_dir / pvd, "frames": frames, "reference": r["x"][0],
                          "times": [float(v) for v in r["arc_length"]]}
    return out, lat, model, r["x"][-1]


def _run_hysteresis(s, callback, out_dir, checkpoint=None):
    from springfem.protocols.hysteresis import hysteresis

    out, lat, model, x = _run_relax(s, callback)
    p, pvd = s["protocol"], s["output"]["pvd"]
    r = hysteresis(model, x, amplitude=p["amplitude"], step=p["step"], cycles=p["cycles"],
                   method=s["solver"]["method"], callback=callback, **_tolerances(s["solver"]),
                   checkpoint=checkpoint)
    out.update(z_mid=r["z_mid"].tolist(), z_avg=r["z_avg"].tolist(),
               loop_area=float(r["loop_area"]), loop_areas=np.asarray(r["loop_areas"]).tolist(),
               n_jumps=int(r["n_jumps"]), n_plateaus=int(r["n_plateaus"]),
               self_intersecting=bool(r["self_intersecting"]),
               converged=bool(out["converged"] and r["converged"]),
               nit=int(out["nit"] + r["nit"]))  # every relaxation, resumed ones too
    if pvd is not None:
        # the imposed height Z_mid goes up and down again: the PVD time is the record index,
        # each frame names its Z_mid and Z_avg in field data
        frames = [{"x": xk, "field_data": {"z_mid": float(zm), "z_avg": float(za)}}
                  for zm, za, xk in zip(r["z_mid"], r["z_avg"], r["x_released"])]
        out["_series"] = {"path": out_dir / pvd, "frames": frames}
    return out, lat, model, r["x_released"][-1]


def _run_bistability(s, callback, out_dir):
    from springfem.protocols.bistability import survey

    out, lat, model, x = _run_relax(s, callback)
    p = s["protocol"]
    r = survey(model, x, tol=p["tol"], kick=p["kick"], trials=p["trials"], seed=p["seed"],
               method=s["solver"]["method"], callback=callback, **_tolerances(s["solver"]))
    out.update(n_surveyed=int(r["n_surveyed"]), n_bistable=int(r["n_bistable"]),
               bistable_nodes=np.flatnonzero(r["bistable"]).tolist())
    point_data = {"bistable": r["bistable"].astype(float), "angular_deficit": r["angular_deficit"],
                  "other_energy": r["other_energy"]}
    return out, lat, model, x, point_data


def _write_outputs(output, out_dir, lattice, model, x, point_data=None, view="oblique",
                   series=None, meta=None):
    """Write the ``[output]`` files; return (files, errors).

    ``files``: output name -> path written (every file: ``vtu`` the surface, ``vtu_springs``
    and ``vtm`` beside it, ``pvd`` and its pieces ``pvd_files``); ``errors``: output name ->
    why it could not be written (an OSError: a full disk, say). Each file is written under a
    temporary name and renamed when complete, so a failed write leaves the old file.
    """
    files, errors = {}, {}

    def attempt(name, write):
        try:
            write()
        except OSError as err:
            errors[name] = f"{type(err).__name__}: {err}"

    if series is not None:
        def write_pvd():
            path = io.write_series(series["path"], lattice, iter(series["frames"]),
                                   times=series.get("times"), reference=series.get("reference"))
            pieces = io.series_files(path)
            files.update(pvd=str(path), pvd_files=[str(q) for q in pieces[1:]])
        attempt("pvd", write_pvd)
    if output["vtu"] is not None:
        def write_vtu():
            path = io.write_vtu(out_dir / output["vtu"], lattice, x, gradient=model.gradient(x),
                                point_data=point_data, field_data=meta)
            surface, springs, vtm = io.vtu_files(path)
            files.update(vtu=str(surface), vtu_springs=str(springs), vtm=str(vtm))
        attempt("vtu", write_vtu)
    if output["png"] is not None:
        def write_png():
            path = io.snapshot_png(out_dir / output["png"], lattice, x, view=view)
            files["png"] = None if path is None else str(path)
        attempt("png", write_png)
    return files, errors


def _metadata(s, result):
    """Run metadata for the VTU field data: what ran, how it ended, the scene."""
    from springfem import __version__

    keys = ("protocol", "energy", "grad_norm", "grad_norm_rel", "gtol_abs", "converged", "nit",
            "eta")
    meta = {k: result[k] for k in keys if result.get(k) is not None}
    meta.update(springfem_version=__version__, scene=dumps_toml(s))
    return meta


def output_paths(scene, out_dir):
    """Every file the ``[output]`` table of a resolved scene names, by output name.

    The VTU output is three files (:func:`springfem.io.vtu_files`); a PVD series writes its
    pieces beside the ``.pvd``.
    """
    out_dir = Path(out_dir)
    paths = {}
    for name, rel in scene["output"].items():
        if rel is not None:
            paths[name] = io.vtu_files(out_dir / rel) if name == "vtu" else [out_dir / rel]
    return paths


def check_outputs(scene, out_dir):
    """Check, before a run, that every ``[output]`` file can be written inside ``out_dir``.

    Raises
    ------
    SceneError
        Naming the ``[output]`` key, for a path outside ``out_dir`` (also through a
        symbolic link), an existing directory in the way, or a folder that is not writable.
    """
    root = Path(out_dir).resolve()
    for name, paths in output_paths(scene, out_dir).items():
        key = f"[output] {name}"
        for path in paths:
            where = path.resolve()
            if not where.is_relative_to(root):
                raise SceneError(key, f"{scene['output'][name]!r} is outside the output folder "
                                      f"{root}: give a path inside it")
            if where.is_dir():
                raise SceneError(key, f"{where} is a directory, not a file")
        try:
            writable_dir(paths[0].parent, "its folder")
        except StoreError as err:
            raise SceneError(key, str(err)) from None
        for path in paths:  # what a crash in the middle of an earlier write left behind
            for tmp in path.parent.glob(f".tmp-{glob.escape(path.stem)}.*{path.suffix}"):
                if re.fullmatch(rf"\.tmp-{re.escape(path.stem)}\.[0-9a-f]{{8}}"
                                rf"{re.escape(path.suffix)}", tmp.name):
                    tmp.unlink(missing_ok=True)


def _tolerance_info(solver, model, grad_norm):
    """What ``converged`` was judged against, each with its unit named."""
    unit = force_unit(model)
    return {"gtol": solver["gtol"], "gtol_unit": "k a" if solver.get("gtol_abs") is None
            else "absolute (energy / length)",
            "gtol_abs": absolute_gtol(model, solver["gtol"], solver.get("gtol_abs")),
            "force_unit": unit, "grad_norm_rel": float(grad_norm) / unit}


def run_scene(scene, out_dir=None, callback=None, checkpoint=None):
    """Run a scene's protocol and write the outputs it asks for.

    Parameters
    ----------
    scene : path, mapping or resolved scene
    out_dir : path-like, optional
        Folder that ``[output]`` paths are relative to (created when needed). Default: the
        current directory. Nothing is written unless ``[output]`` asks for it.
    callback : callable, optional
        Passed to every :func:`springfem.relax` call (e.g. a
        :class:`springfem.progress.Progress`); returning True stops that relaxation.
    checkpoint : path-like or springfem.checkpoint.Checkpoint, optional
        Per-step checkpoints of the hysteresis, springback and continuation protocols: a
        re-run continues from the steps saved there (ignored by the other protocols).

    Returns
    -------
    dict
        JSON-able: ``protocol``, ``energy``, ``grad_norm``, ``nit``, ``nfactor``,
        ``converged``, ``status``, ``message``, ``method``, ``backend``, ``n_nodes``,
        ``n_springs``, ``n_hinges``, ``time_s`` and ``files`` (output name -> path written,
        None for a PNG that could not be rendered); with edge springs in a relax scene also
        ``reference_energy`` and ``reference_converged`` of the free sheet relaxed from flat
        (``nit`` then counts only the relaxation that follows); for shape ``eta``,
        ``eta_distance``, ``eta_fit`` (the reading of eta, ``[protocol] eta`` and ``fit``),
        ``R``, ``angle``, ``surface``, ``energy_flat`` (``nit`` and ``nfactor`` then count
        both relaxations); for modes ``relaxed``, ``n_zero``, ``n_negative``, ``n_rigid``,
        ``n_floppy``, ``n_self_stress``, ``gap``, ``threshold``, ``lambda_max``,
        ``maxwell_floppy``, ``modes_method``, ``rigid`` and ``floppiness_by_class`` (see
        :func:`springfem.modes.floppiness_by_class`; the reading ``rigid`` asks for) (the VTU
        then carries the point vectors ``floppiness`` (that reading), ``floppiness_floppy``,
        ``floppiness_null`` and, with ``write_modes``, ``mode_0``, ...).
    """
    t0 = time.perf_counter()
    s = load_scene(scene)
    if s["protocol"]["type"] == "bulk-modulus":
        from springfem.periodic import run_bulk_modulus_scene

        result = {"protocol": "bulk-modulus", **run_bulk_modulus_scene(s)}
        result.update(time_s=time.perf_counter() - t0, files={})
        return result
    out_dir = Path.cwd() if out_dir is None else Path(out_dir)
    if any(s["output"].values()):
        check_outputs(s, out_dir)  # before the run, not after it
    typ = s["protocol"]["type"]
    counter = _Counter(callback)
    if typ in ("hysteresis", "bistability", "springback", "continuation"):
        ck = {} if typ == "bistability" else {"checkpoint": checkpoint}
        run = {"hysteresis": _run_hysteresis, "bistability": _run_bistability,
               "springback": _run_springback, "continuation": _run_continuation}[typ]
        out, lat, model, x, *extra = run(s, counter, out_dir, **ck)
    else:
        run = {"shape": _run_shape, "modes": _run_modes,
               "flip": _run_flip}.get(typ, _run_relax)
        out, lat, model, x, *extra = run(s, counter)  # extra: point data for the VTU
    if typ in ("bistability", "flip"):
        # every relaxation of the protocol: the iterations its relaxations reported through
        # the callback (the survey's relaxations return no count of their own)
        out["nit"] = counter.calls
    series = out.pop("_series", None)
    result = {"protocol": typ, **out, "n_nodes": int(lat.n_nodes),
              "n_springs": int(lat.n_springs), "n_hinges": int(model.n_hinges),
              **_tolerance_info(s["solver"], model, out["grad_norm"]),
              "time_s": time.perf_counter() - t0}
    # A shaped cylinder is seen end-on, along its generator (the x axis).
    view = "x" if s["protocol"]["type"] in ("shape", "springback") else "oblique"
    files, errors = _write_outputs(s["output"], out_dir, lat, model, x, *extra, view=view,
                                   series=series, meta=_metadata(s, result))
    result["files"] = files
    if series is not None and "pvd" in files:
        result["series"] = files["pvd"]
    if errors:
        result["write_errors"] = errors
    return result


class _Counter:
    """A relax callback that counts the iterations it sees, passing each call on."""

    def __init__(self, callback):
        self.callback, self.calls = callback, 0

    def __call__(self, res):
        self.calls += 1
        return None if self.callback is None else self.callback(res)


# --------------------------------------------------------------------------------------
# TOML output
# --------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _toml_key(key):
    return key if _BARE_KEY.fullmatch(key) else json.dumps(key, ensure_ascii=False)


def _toml_value(v):
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if _is_int(v):
        return str(int(v))
    if _is_real(v):
        return repr(float(v))  # 'inf', '-inf', 'nan' and '1e-10' are valid TOML too
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)  # JSON escapes are TOML basic-string escapes
    if isinstance(v, Mapping):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()
                          if x is not None)
        return "{ " + items + " }" if items else "{}"
    if isinstance(v, list | tuple | np.ndarray):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


#: Comments that :func:`dumps_scene` writes for keys without a value.
UNSET_NOTES = {"radius": "automatic: 0.1 a sqrt(n / 3), n the number of unknowns",
               "node": "automatic: the interior apex nearest the middle of the sheet",
               "radial": "none", "wall": "none", "vtu": "not written", "png": "not written",
               "gtol_abs": "none: gtol (units of k a) applies"}


def dumps_scene(scene):
    """A resolved scene as TOML text, unset keys explained in comments (``--print-scene``)."""
    return dumps_toml(scene, notes=UNSET_NOTES)


def dumps_toml(data, notes=None):
    """Write a nested dict of tables as TOML text (keys holding None become comments).

    Top-level values that are dicts become ``[tables]``; dicts nested deeper become inline
    tables, lists of dicts arrays of inline tables. ``tomllib.loads(dumps_toml(d))`` gives
    back ``d`` without its None values; ``notes`` maps such keys to their comment text.

    Examples
    --------
    >>> print(dumps_toml({"lattice": {"type": "random", "rows": 8}, "output": {"vtu": None}}))
    [lattice]
    type = "random"
    rows = 8
    <BLANKLINE>
    [output]
    # vtu: not set
    <BLANKLINE>
    """
    lines = [f"{_toml_key(k)} = {_toml_value(v)}" for k, v in data.items()
             if v is not None and not isinstance(v, Mapping)]
    for name, table in data.items():
        if not isinstance(table, Mapping):
            continue
        if lines:
            lines.append("")
        lines.append(f"[{_toml_key(name)}]")
        for key, v in table.items():
            if v is None:
                text = f"# {key}: {(notes or {}).get(key, 'not set')}"
            else:
                text = f"{_toml_key(key)} = {_toml_value(v)}"
            lines.append(text)
    return "\n".join(lines) + "\n"
