"""Lattices from meshes: :func:`from_mesh`, the reading and the merging of points.

Any triangle mesh meshio reads (.msh, .obj, .stl, .vtu, .ply, ...), a .vtp or legacy .vtk
file (read with pyvista), or a pyvista dataset becomes a
:class:`~springfem.lattices.Lattice`; a state written by :func:`springfem.io.write_vtu`
(its ``.vtu`` with the springs file beside it, or its ``.vtm``) comes back with its own
springs, spacing and hinge constants.
"""

from __future__ import annotations

import contextlib
import io
import os
import warnings
from pathlib import Path

import meshio
import numpy as np

from .lattice import _BOOL_SUFFIX, _INFO_KEY, Lattice, spring_lengths
from .snapshot import SPACING_FIELD, combine, saved_bending, snapshot_parts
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
    """Return (meshio.Mesh, path or None); a springfem snapshot as one mesh of both files."""
    if isinstance(mesh_or_path, meshio.Mesh):
        return mesh_or_path, None
    if _is_pyvista(mesh_or_path):
        return _from_pyvista(mesh_or_path), None
    if type(mesh_or_path).__name__ == "MultiBlock" and _is_pyvista_class(mesh_or_path):
        raise TypeError("a pyvista MultiBlock holds several meshes: pass one of its blocks "
                        "(for a state springfem wrote, pass the path of its .vtm instead)")
    if not isinstance(mesh_or_path, str | bytes | os.PathLike):
        raise TypeError(f"expected a meshio.Mesh, a pyvista PolyData or UnstructuredGrid, or "
                        f"the path of a mesh file, got {type(mesh_or_path).__name__}")
    path = Path(os.fsdecode(mesh_or_path))
    _check_file(path)
    parts = snapshot_parts(path)
    if parts is not None:
        surface, springs = (_read_file(part) for part in parts)
        return combine(surface, springs, parts[1].name), path
    if path.name.lower().endswith("_springs.vtu") and _is_springs_file(path):
        stem = path.name[: -len("_springs.vtu")]
        raise ValueError(f"{path.name} holds the springs of a springfem snapshot, not its "
                         f"triangles: give {stem}.vtu or {stem}.vtm")
    if path.suffix.lower() in _PYVISTA_SUFFIXES:
        return _read_with_pyvista(path), path
    return _read_file(path), path


def _check_file(path):
    if not path.exists():
        raise FileNotFoundError(2, "mesh file not found", str(path))
    if not path.is_file():
        raise ValueError(f"{path} is not a regular file (a FIFO, a device or a folder)")
    if path.stat().st_size == 0:
        raise ValueError("the mesh file is empty (0 bytes)")


def _read_file(path):
    """``meshio.read(path)``, with meshio's printed lines kept off stdout and stderr.

    meshio prints its failed format guesses and warnings, and calls ``sys.exit`` when no
    reader works: what it printed becomes part of the error instead.
    """
    _check_file(path)
    if _empty_vtu(path):  # which meshio 5.3 cannot read
        raise ValueError(_EMPTY)
    said = io.StringIO()
    with warnings.catch_warnings(), contextlib.redirect_stdout(said), \
            contextlib.redirect_stderr(said):
        # meshio 5.3 on numpy 2 overflows while sniffing ASCII STL headers (harmless)
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        try:
            return meshio.read(path)
        except SystemExit:
            err = None
        except Exception as e:  # meshio's ReadError, a parser's KeyError or ValueError
            err = e
    why = " ".join(line.strip() for line in said.getvalue().splitlines() if line.strip())
    why = why or (str(err) if err is not None else "")
    raise ValueError(f"meshio cannot read {path.name}" + (f": {why}" if why else "")) from None


_PYVISTA_SUFFIXES = (".vtp", ".vtk")


def _is_pyvista_class(obj):
    """Whether ``obj`` is of a pyvista class (told without importing pyvista)."""
    return any(c.__module__.split(".")[0] == "pyvista" for c in type(obj).__mro__)


def _is_pyvista(obj):
    """A pyvista dataset (a PolyData, an UnstructuredGrid, ...)."""
    return _is_pyvista_class(obj) and hasattr(obj, "cast_to_unstructured_grid")


def _from_pyvista(dataset):
    import pyvista as pv

    return pv.to_meshio(dataset)


def _read_with_pyvista(path):
    """A .vtp or legacy .vtk file (polydata or unstructured grid), read by VTK.

    Without pyvista a legacy .vtk goes to meshio, which reads unstructured grids only.
    """
    try:
        import pyvista as pv
        from vtkmodules.vtkCommonCore import vtkLogger, vtkObject
    except ImportError:
        if path.suffix.lower() == ".vtk":
            return _read_file(path)
        raise ValueError(f"reading {path.suffix} files needs pyvista (pip install pyvista), "
                         "or convert the mesh to .vtu, .msh or .obj") from None
    # VTK prints its reader's complaints to stderr, through two channels: the error is ours
    shown, level = vtkObject.GetGlobalWarningDisplay(), vtkLogger.GetCurrentVerbosityCutoff()
    vtkObject.GlobalWarningDisplayOff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        dataset = pv.read(path)
    except Exception as err:
        raise ValueError(f"VTK cannot read {path.name} ({type(err).__name__}: {err})") from None
    finally:
        vtkObject.SetGlobalWarningDisplay(shown)
        vtkLogger.SetStderrVerbosity(level)
    if not _is_pyvista(dataset) or dataset.n_points == 0:
        raise ValueError(f"{path.name} holds no points (or is not a mesh VTK reads)")
    return _from_pyvista(dataset)


def _is_springs_file(path):
    """Whether a VTU file has line cells only (the springs file of a snapshot)."""
    try:
        return {b.type for b in _read_file(path).cells} == {"line"}
    except ValueError:
        return False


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
    """Make a Lattice from a mesh: a ``meshio.Mesh``, a pyvista dataset or a mesh file.

    Parameters
    ----------
    mesh_or_path : meshio.Mesh, pyvista.PolyData, pyvista.UnstructuredGrid or path-like
        The mesh, or its file: anything meshio reads (.msh, .obj, .stl, .vtu, .ply, ...),
        and .vtp and legacy .vtk files (read with pyvista, which must be installed). All
        "triangle" cells are used; "line" and "vertex" cells are allowed, any other cell
        type is an error (split quads and polygons into triangles first, e.g. with
        pyvista's ``mesh.triangulate()``).
    rest_length : "current", float or array_like, shape (E,)
        Rest lengths of the springs made from the mesh edges (in the order of
        :meth:`Lattice.edges`): their current lengths, a constant, or one per edge.
    stiffness : float or array_like, shape (E,)
        Stiffness of those springs.
    a : float, optional
        Lattice spacing; default the one the mesh carries (``mesh.info["springfem:a"]``
        from :meth:`Lattice.to_meshio`, field data ``lattice_a`` in files springfem
        wrote), else the median current mesh-edge length.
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
        For a state springfem wrote with a model (:func:`springfem.io.write_vtu` with
        ``model``), ``saved_bending`` holds that model's bending keywords, so that
        ``Model(lat, **lat.saved_bending).energy(lat.points)`` is the energy written.

    Raises
    ------
    ValueError
        For a mesh that cannot be read or used, saying why (and, for coincident points or
        cells that are not triangles, what to do). What meshio prints while reading goes
        into the message, not onto the terminal.
    TypeError
        For an object that is neither a mesh nor a path.

    Notes
    -----
    The springs are the mesh edges unless the mesh has "line" cells with cell data
    ``rest_length``: a state written by :func:`springfem.io.write_vtu` (read from
    ``NAME.vtu`` and ``NAME_springs.vtu`` together, or from ``NAME.vtm``) or a mesh from
    :meth:`Lattice.to_meshio`. Then the lines are the springs, with their
    ``rest_length``, ``stiffness`` (else the ``stiffness`` argument) and ``spring_kind``
    (else 0), and the ``rest_length`` and ``stiffness`` arguments are not used. Point
    data of length N is kept (names with suffix ``":bool"`` become bool arrays without
    the suffix), except the arrays ``write_vtu`` derives (``displacement``, ``height``,
    ``force``); cell data other than the above is dropped.

    Examples
    --------
    >>> from springfem.lattices import equilateral
    >>> surface, springs = equilateral(3, 3).to_pyvista()  # a pyvista PolyData
    >>> lat = from_mesh(surface)
    >>> lat.n_nodes, lat.n_triangles, lat.n_springs
    (9, 8, 16)
    """
    mesh, path = _read_mesh(mesh_or_path)
    types = [block.type for block in mesh.cells]
    bad = sorted(set(types) - set(_CELL_TYPES_OK))
    if bad:
        hint = ("; split the cells into triangles first (pyvista: mesh.triangulate(); gmsh: "
                "without Recombine)" if set(bad) & _SPLITTABLE else "")
        raise ValueError(f"unsupported cell types {bad}: only triangle, line and vertex "
                         f"cells{hint}")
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
    try:
        triangles, topo = _validate_mesh(points, triangles)
    except ValueError as err:
        if not str(err).startswith("coincident points") or merge_points:
            raise
        raise ValueError(f"{err}: merge points at the same position with merge_points=True "
                         "(in a scene: [lattice] merge_points = true)") from None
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
    field_data = getattr(mesh, "field_data", None) or {}
    if own is None and path is not None and SPACING_FIELD in field_data:
        warnings.warn(f"{path.name} is a springfem surface without its springs file "
                      f"({path.stem}_springs.vtu): the springs are rebuilt from the mesh "
                      "edges at the rest_length given; keep the files of a snapshot together "
                      "to load the state as it was written", LatticeWarning, stacklevel=2)
    if a is None:
        info = mesh.info if isinstance(mesh.info, dict) else {}
        a = info.get(_INFO_KEY) or _field_number(field_data, SPACING_FIELD) or spacing
    lat = Lattice.__new__(Lattice)
    lat._set(points, triangles, springs, rest, stiff, kind, point_data, a, topo)
    lat._validate_springs()
    if own is not None:
        lat.saved_bending = saved_bending(field_data, len(lat.hinges()))
    return lat


_SPLITTABLE = {"quad", "polygon", "quad8", "quad9", "triangle6", "triangle7"}


def _field_number(field_data, name):
    """The first value of field data ``name`` as a float, or None."""
    if name not in field_data:
        return None
    v = np.asarray(field_data[name], dtype=float).ravel()
    return float(v[0]) if v.size else None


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
