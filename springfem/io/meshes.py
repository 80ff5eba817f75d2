"""The meshio meshes of a lattice snapshot: a surface and a springs block, with their arrays."""

from __future__ import annotations

from collections.abc import Mapping

import meshio
import numpy as np

from springfem.lattices import spring_lengths
from springfem.lattices.snapshot import BOOL_SUFFIX, DERIVED_POINT_DATA, SPRING_DATA

__all__ = ["to_meshes", "spring_strain_energy", "triangle_normals", "node_array", "per_item",
           "DERIVED_POINT_DATA", "SPRING_DATA", "DERIVED_CELL_DATA", "BOOL_SUFFIX"]

#: Cell arrays that :func:`springfem.io.write_vtu` derives from x.
DERIVED_CELL_DATA = ("strain", "spring_energy", "normal")
# DERIVED_POINT_DATA: the point arrays write_vtu derives from x, reference and gradient;
# SPRING_DATA: the lattice's own spring arrays, so that the file reads back into a lattice;
# BOOL_SUFFIX: bool point data is written as uint8 under name + BOOL_SUFFIX. They are
# defined with the reading side (springfem.lattices.snapshot).


def node_array(a, n, name, *, finite=True):
    """Return `a` as a float (n, 3) array of node vectors; accept (n, 3) or flat (3n,).

    Parameters
    ----------
    a : array_like, shape (n, 3) or (3n,)
        Positions or another vector per node.
    n : int
        Number of nodes.
    name : str
        Named in the error message.
    finite : bool
        Reject non-finite entries.

    Returns
    -------
    ndarray of float, shape (n, 3)

    Raises
    ------
    ValueError
        For another shape, or (with ``finite``) a NaN or infinity, naming the first nodes.
    """
    a = np.asarray(a, dtype=float)
    if a.shape == (3 * n,):
        a = a.reshape(n, 3)
    if a.shape != (n, 3):
        raise ValueError(f"{name} must have shape ({n}, 3) or ({3 * n},), got {a.shape}")
    if finite and not np.isfinite(a).all():
        bad = np.flatnonzero(~np.isfinite(a).all(axis=1))
        raise ValueError(f"{name} is not finite at {bad.size} node(s), first {bad[:5].tolist()}")
    return a


def spring_strain_energy(x, springs, rest_length, stiffness):
    """Return per-spring strain ``(L - l) / l`` and energy ``k (L - l)**2 / 2``.

    Parameters
    ----------
    x : (N, 3) float array
        Node positions.
    springs : (S, 2) int array
        End nodes of each spring.
    rest_length, stiffness : (S,) float arrays
        ``l`` and ``k`` of each spring.

    Returns
    -------
    strain, energy : (S,) float arrays
        A spring of zero rest length has infinite (or NaN) strain.
    """
    dL = spring_lengths(springs, x) - rest_length
    with np.errstate(divide="ignore", invalid="ignore"):
        strain = dL / rest_length
    return strain, 0.5 * stiffness * dL**2


def triangle_normals(x, triangles):
    """Return the (T, 3) unit normals of `triangles` at positions `x` (NaN if degenerate)."""
    p0, p1, p2 = (x[triangles[:, k]] for k in range(3))
    n = np.cross(p1 - p0, p2 - p0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return n / np.linalg.norm(n, axis=1, keepdims=True)


# -- assembling the meshio.Mesh ---------------------------------------------------------


def per_item(a, n, what):
    """Check that `a` holds one value (or one row) for each of `n` items.

    Parameters
    ----------
    a : array_like, shape (n,) or (n, k)
    n : int
        Number of items (nodes, springs or triangles).
    what : str
        Named in the error message.

    Returns
    -------
    ndarray, shape (n,) or (n, k)
        ``a`` as an array, its dtype kept.

    Raises
    ------
    ValueError
        For any other shape.
    """
    a = np.asarray(a)
    if a.ndim not in (1, 2) or a.shape[0] != n:
        raise ValueError(f"{what} must have shape ({n},) or ({n}, k), got {a.shape}")
    return a


def _put(dst, name, value, what):
    if name in dst:
        raise ValueError(f"{what} {name!r} clashes with an array of that name already written")
    dst[name] = value


def _point_data(lattice, x, reference, gradient, extra):
    n = lattice.n_nodes
    out = {}
    if reference is not None:
        out["displacement"] = x - reference
    out["height"] = x[:, 2].copy()
    if gradient is not None:
        out["force"] = -node_array(gradient, n, "gradient", finite=False)
    for source, what in ((lattice.point_data, "lattice point_data"), (extra, "point_data")):
        for name, a in (source or {}).items():
            a = per_item(a, n, f"{what} {name!r}")
            if a.dtype == bool:  # VTU has no bool: the convention of Lattice.to_meshio
                name, a = name + BOOL_SUFFIX, a.astype(np.uint8)
            _put(out, name, a, what)
    return out


def _block_of(name, a, sizes):
    """Decide from its length which block a user cell array describes."""
    a = np.asarray(a)
    hits = [b for b, size in sizes.items() if a.ndim in (1, 2) and a.shape[0] == size]
    if len(hits) == 1:
        return {hits[0]: a}
    want = " or ".join(f"{b} ({size},...)" for b, size in sizes.items())
    if hits:
        raise ValueError(
            f"cell_data {name!r} of length {a.shape[0]} is ambiguous: the lattice has as many "
            f"springs as triangles; pass {{'line': array}} or {{'triangle': array}} instead"
        )
    raise ValueError(f"cell_data {name!r} has shape {a.shape}, expected one of {want}")


def _cell_data(lattice, x, sizes, extra):
    """Return {name: {block: array}} for the blocks in `sizes`."""
    out = {}
    if "line" in sizes:
        strain, energy = spring_strain_energy(
            x, lattice.springs, lattice.rest_length, lattice.stiffness
        )
        for name in SPRING_DATA:
            out[name] = {"line": np.asarray(getattr(lattice, name))}
        out["strain"] = {"line": strain}
        out["spring_energy"] = {"line": energy}
    if "triangle" in sizes:
        out["normal"] = {"triangle": triangle_normals(x, lattice.triangles)}
    for name, value in (extra or {}).items():
        if isinstance(value, Mapping):
            unknown = set(value) - set(sizes)
            if unknown:
                raise ValueError(f"cell_data {name!r}: no {sorted(unknown)} block to put it on")
            blocks = {
                b: per_item(a, sizes[b], f"cell_data {name!r}[{b!r}]") for b, a in value.items()
            }
            if len({a.shape[1:] for a in blocks.values()}) > 1:
                raise ValueError(f"cell_data {name!r}: blocks differ in number of components")
        else:
            blocks = _block_of(name, value, sizes)
        _put(out, name, blocks, "cell_data")
    return out


def _positions(lattice, x, reference):
    """(x, reference or None) as (N, 3) arrays; no reference when x is the reference itself."""
    n = lattice.n_nodes
    points = node_array(lattice.points, n, "lattice.points")
    if x is None:
        return points, None
    x_is_ref = x is (lattice.points if reference is None else reference)
    x = node_array(x, n, "x")
    if x_is_ref:
        return x, None
    return x, points if reference is None else node_array(reference, n, "reference")


def to_meshes(lattice, x=None, *, reference=None, gradient=None, point_data=None,
              cell_data=None):
    """The two :class:`meshio.Mesh` blocks that :func:`springfem.io.write_vtu` writes.

    Parameters
    ----------
    lattice, x, reference, gradient, point_data, cell_data
        As :func:`springfem.io.write_vtu` takes them.

    Returns
    -------
    dict
        ``"surface"``: the triangles with every point array and the triangle arrays;
        ``"springs"``: the springs as lines with the spring arrays. No array is padded.
    """
    x, ref = _positions(lattice, x, reference)
    sizes = {"triangle": lattice.n_triangles, "line": lattice.n_springs}
    cdata = _cell_data(lattice, x, {b: n for b, n in sizes.items() if n > 0}, cell_data)
    conn = {"triangle": lattice.triangles, "line": lattice.springs}
    out = {}
    for name, block in (("surface", "triangle"), ("springs", "line")):
        cells = [(block, np.asarray(conn[block], dtype=np.int64).reshape(-1, 3 if block ==
                                                                           "triangle" else 2))]
        data = {k: [np.asarray(v[block])] for k, v in cdata.items() if block in v}
        pdata = _point_data(lattice, x, ref, gradient, point_data) if name == "surface" else {}
        out[name] = meshio.Mesh(x, cells if sizes[block] else [], point_data=pdata,
                                cell_data=data if sizes[block] else {})
    return out
