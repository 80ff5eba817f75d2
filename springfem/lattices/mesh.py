"""Lattices from mesh files: :func:`from_mesh`, the reading and the merging of points.

Any triangle mesh meshio reads (.msh, .obj, .stl, .vtu, .ply, ...) becomes a
:class:`~springfem.lattices.Lattice`; a VTU written from
:meth:`~springfem.lattices.Lattice.to_meshio` comes back with its own springs.
"""

from __future__ import annotations

import contextlib
import os
import sys
import warnings
from pathlib import Path

import meshio
import numpy as np

from .lattice import _BOOL_SUFFIX, _INFO_KEY, Lattice, spring_lengths
from .validation import (
    SPACING_RANGE,
    ZERO_AREA,
    LatticeWarning,
    ZeroAreaError,
    _as_points,
    _fmt,
    _per_spring,
    _validate_mesh,
)

__all__ = ["from_mesh"]

_CELL_TYPES_OK = ("triangle", "line", "vertex")


def _read_mesh(mesh_or_path):
    """Return (meshio.Mesh, path or None)."""
    if isinstance(mesh_or_path, meshio.Mesh):
        return mesh_or_path, None
    path = Path(os.fspath(mesh_or_path))
    if not path.exists():
        raise FileNotFoundError(2, "mesh file not found", str(path))
    if not path.is_file():
        raise ValueError(f"{path} is not a regular file (a FIFO, a device or a folder)")
    if path.stat().st_size == 0:
        raise ValueError("the mesh file is empty (0 bytes)")
    if _empty_vtu(path):  # which meshio 5.3 cannot read
        raise ValueError(_EMPTY)
    with warnings.catch_warnings(), contextlib.redirect_stdout(sys.stderr):
        # meshio 5.3 on numpy 2 overflows while sniffing ASCII STL headers (harmless); it
        # prints its failed format guesses to stdout and calls sys.exit when it gives up.
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        try:
            return meshio.read(path), path
        except SystemExit:
            raise ValueError(f"meshio cannot read {path}") from None


_EMPTY = "the mesh is empty (no triangles)"


def _empty_vtu(path):
    """Whether ``path`` is a VTU file of no points (its header says so)."""
    if path.suffix.lower() != ".vtu":
        return False
    with open(path, "rb") as f:
        head = f.read(4096)
    return b'NumberOfPoints="0"' in head


def _zero_area(points, triangles, degenerate):
    """``triangles`` without those of zero area (``"drop"``, with a warning), or ValueError.

    A triangle has zero area when its doubled area is at most :data:`ZERO_AREA` times its
    longest edge squared. Triangles with a node index out of range are left to the checks
    of the mesh, which name them.
    """
    n = len(points)
    ok = ((triangles >= 0) & (triangles < n)).all(axis=1)
    tri = np.where(ok[:, None], triangles, 0)
    p0, p1, p2 = (points[tri[:, k]] for k in range(3))
    edges = [p1 - p0, p2 - p1, p0 - p2]
    scale = np.max([np.abs(e).max(axis=1) for e in edges], axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):  # scaled first: no overflow
        u, v, w = (e / scale[:, None] for e in edges)
        longest = np.max([np.einsum("ij,ij->i", e, e) for e in (u, v, w)], axis=0)
        flat = np.linalg.norm(np.cross(u, v), axis=1) <= ZERO_AREA * longest
    bad = np.flatnonzero(flat & ok & (scale > 0))
    if not len(bad):
        return triangles
    first = f"triangle {bad[0]} (nodes {', '.join(map(str, triangles[bad[0]]))})"
    if degenerate != "drop":
        others = f" (and {len(bad) - 1} more: {_fmt(bad)})" if len(bad) > 1 else ""
        raise ZeroAreaError(f"{first} has zero area{others}: its corners are collinear")
    many = f"{len(bad)} triangles of zero area: {first}, all {_fmt(bad)}"
    warnings.warn(f"dropped {many if len(bad) > 1 else '1 triangle of zero area: ' + first}",
                  LatticeWarning, stacklevel=3)
    return np.delete(triangles, bad, axis=0)


def _spacing(points, edges):
    """The median edge length, computed without overflow; ValueError outside SPACING_RANGE."""
    d = points[edges[:, 0]] - points[edges[:, 1]]
    a = float(np.median(np.hypot(np.hypot(d[:, 0], d[:, 1]), d[:, 2])))
    lo, hi = SPACING_RANGE
    if not lo <= a <= hi:
        raise ValueError(f"its edges are {a:.3g} long (the median), outside [{lo:g}, {hi:g}]: "
                         "lengths that far from 1 overflow or vanish when squared; rescale its "
                         "coordinates")
    return a


def _merge_points(points, triangles, springs, point_data):
    """Merge exactly coincident points, keeping the first occurrence (order preserved)."""
    _, first, inverse = np.unique(points, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keep = first[order]
    remap = rank[inverse.ravel()]
    pdata = {name: arr[keep] for name, arr in point_data.items()}
    springs = None if springs is None else remap[springs]
    return points[keep], remap[triangles], springs, pdata


def from_mesh(mesh_or_path, rest_length="current", stiffness=1.0, *, a=None, merge_points=None,
              degenerate="error"):
    """Make a Lattice from a ``meshio.Mesh`` or any mesh file meshio reads.

    Parameters
    ----------
    mesh_or_path : meshio.Mesh or path-like
        The mesh (.msh, .obj, .stl, .vtu, .ply, ...). All "triangle" blocks are used; "line"
        and "vertex" blocks are allowed, any other cell type is an error.
    rest_length : "current", float or array_like, shape (E,)
        Rest lengths of the springs made from the mesh edges (in the order of
        :meth:`Lattice.edges`): their current lengths, a constant, or one per edge.
    stiffness : float or array_like, shape (E,)
        Stiffness of those springs.
    a : float, optional
        Lattice spacing; default ``mesh.info["springfem:a"]`` when present (meshes made by
        :meth:`Lattice.to_meshio`), else the median current mesh-edge length.
    merge_points : bool, optional
        Merge exactly coincident points first. Default: True for ``.stl`` files (STL
        stores every triangle's vertices separately; meshio's reader already merges them
        too), False otherwise, where coincident points are an error.
    degenerate : {"error", "drop"}
        A triangle of zero area (collinear corners) is an error naming it and its nodes;
        ``"drop"`` leaves such triangles out, with a
        :class:`~springfem.lattices.validation.LatticeWarning`.

    Returns
    -------
    Lattice

    Notes
    -----
    If the mesh has "line" cells and cell data ``rest_length`` (a VTU written from
    :meth:`Lattice.to_meshio`), the lines are the springs, with their ``rest_length``,
    ``stiffness`` (else the ``stiffness`` argument) and ``spring_kind`` (else 0); the
    ``rest_length`` and ``stiffness`` arguments are then not used. Point data of length N
    is kept (names with suffix ``":bool"`` become bool arrays without the suffix); cell
    data other than the above is dropped.
    """
    mesh, path = _read_mesh(mesh_or_path)
    types = [block.type for block in mesh.cells]
    bad = sorted(set(types) - set(_CELL_TYPES_OK))
    if bad:
        raise ValueError(f"unsupported cell types {bad}: only triangle, line and vertex cells")
    tri_blocks = [b for b, t in enumerate(types) if t == "triangle"]
    if not len(mesh.points) or not (set(types) - {"vertex"}):
        raise ValueError(_EMPTY)
    if not tri_blocks:
        raise ValueError(f"the mesh has no triangle cells (cell types: {sorted(set(types))})")
    points = _as_points(mesh.points)
    triangles = np.concatenate([mesh.cells[b].data for b in tri_blocks]).astype(np.int64)
    if not len(triangles):
        raise ValueError(_EMPTY)
    point_data = {}
    for name, arr in mesh.point_data.items():
        arr = np.asarray(arr)
        if len(arr) != len(points):
            continue
        if name.endswith(_BOOL_SUFFIX):
            name, arr = name[: -len(_BOOL_SUFFIX)], arr.astype(bool)
        point_data[name] = arr

    own = _own_springs(mesh, types)
    if merge_points is None:
        merge_points = path is not None and path.suffix.lower() == ".stl"
    if merge_points:
        springs = None if own is None else own[0]
        points, triangles, springs, point_data = _merge_points(points, triangles, springs,
                                                               point_data)
        own = None if own is None else (springs, *own[1:])

    if degenerate not in ("error", "drop"):
        raise ValueError(f"degenerate must be 'error' or 'drop', got {degenerate!r}")
    if np.isfinite(points).all():  # else the mesh checks name the points
        triangles = _zero_area(points, triangles, degenerate)
    triangles, topo = _validate_mesh(points, triangles)
    spacing = _spacing(points, topo.edges)
    if own is not None:
        springs, rest, stiff, kind = own
        stiff = stiffness if stiff is None else stiff
    else:
        springs, kind = topo.edges, None
        lengths = spring_lengths(springs, points)
        if isinstance(rest_length, str):
            if rest_length != "current":
                raise ValueError(f"rest_length must be 'current', a number or an array, "
                                 f"got {rest_length!r}")
            rest = lengths
        else:
            rest = _per_spring(rest_length, len(springs), "rest_length")
        stiff = stiffness
    if a is None:
        info = mesh.info if isinstance(mesh.info, dict) else {}
        a = info.get(_INFO_KEY) or spacing
    lat = Lattice.__new__(Lattice)
    lat._set(points, triangles, springs, rest, stiff, kind, point_data, a, topo)
    lat._validate_springs()
    return lat


def _own_springs(mesh, types):
    """(springs, rest, stiffness or None, kind or None) from line cells with rest_length data."""
    lines = [b for b, t in enumerate(types) if t == "line"]
    if not lines or "rest_length" not in mesh.cell_data:
        return None

    def gather(name, dtype):
        if name not in mesh.cell_data:
            return None
        return np.concatenate([np.asarray(mesh.cell_data[name][b]).ravel() for b in lines]
                              ).astype(dtype)

    springs = np.concatenate([mesh.cells[b].data for b in lines]).astype(np.int64)
    return (springs, gather("rest_length", np.float64), gather("stiffness", np.float64),
            gather("spring_kind", np.int8))
