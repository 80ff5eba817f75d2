"""Input checks of a lattice: array coercion, mesh validity, orientation, spring data.

Every check is vectorised and raises ``ValueError`` naming the offending indices; usable
but suspicious input gives a :class:`LatticeWarning`. :class:`~springfem.lattices.Lattice`
runs them on construction (docs of its ``validate`` parameter list them all).
"""

from __future__ import annotations

import warnings
from numbers import Real

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .topology import _edge_keys, _Topology

__all__ = ["LatticeWarning", "ZeroAreaError", "SPACING_RANGE", "STIFFNESS_RANGE", "ZERO_AREA"]

#: Lattice spacings (and mesh edge lengths) that the energies can take: lengths are
#: squared, and hinges multiply four of them, so lengths far from 1 overflow or vanish.
SPACING_RANGE = (1e-50, 1e50)
#: Spring stiffnesses (and hinge constants over the spacing squared) that the energies can
#: take: forces are squared in the solvers' norms, so stiffnesses far from 1 overflow.
STIFFNESS_RANGE = (1e-50, 1e50)
#: A triangle whose doubled area is at most this times its longest edge squared (its
#: height over its longest edge) has zero area: its corners are collinear.
ZERO_AREA = 1e-12


class LatticeWarning(UserWarning):
    """A lattice is usable but suspicious (re-oriented triangles, impossible rest lengths)."""


class ZeroAreaError(ValueError):
    """A mesh triangle of zero area (collinear corners): ``from_mesh(degenerate="drop")``
    leaves such triangles out instead."""


# --------------------------------------------------------------------------------------
# coercion of user arrays and numbers
# --------------------------------------------------------------------------------------


def _fmt(idx, limit=10):
    """Format indices (or index tuples) for an error message, truncated after ``limit``."""
    idx = np.asarray(idx)
    items = [tuple(int(v) for v in row) if idx.ndim > 1 else int(row) for row in idx[:limit]]
    text = ", ".join(str(v) for v in items)
    more = f", ... ({len(idx)} in total)" if len(idx) > limit else ""
    return f"[{text}{more}]"


def _as_points(points):
    """Return points as a C-contiguous (N, 3) float64 array; (N, 2) gets z = 0."""
    dtype = getattr(points, "dtype", None)
    if dtype is not None and dtype.kind == "f" and dtype.itemsize < 8:
        warnings.warn(f"points of dtype {dtype} are upcast to float64: their rounding "
                      "(relative 1e-7 for float32) stays in the lattice", LatticeWarning,
                      stacklevel=3)
    p = np.array(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise ValueError(f"points must have shape (N, 3) or (N, 2), got {p.shape}")
    if p.shape[1] == 2:
        p = np.column_stack([p, np.zeros(len(p))])
    return np.ascontiguousarray(p)


def _as_index_array(values, width, name):
    """Return an (M, width) int64 array (a private copy), rejecting non-integer input."""
    arr = np.asarray(values)
    if arr.size == 0:
        arr = arr.reshape(0, width)
    if arr.ndim != 2 or arr.shape[1] != width:
        raise ValueError(f"{name} must have shape (M, {width}), got {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or arr.size == 0):
        if not np.issubdtype(arr.dtype, np.floating) or np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must contain integer node indices")
    return np.array(arr, dtype=np.int64)


def _per_spring(values, n, name, dtype=np.float64):
    """Broadcast a scalar or check an (n,) array of per-spring values."""
    arr = np.asarray(values, dtype=dtype)
    if arr.ndim == 0:
        return np.full(n, arr, dtype=dtype)
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    return np.array(arr, dtype=dtype)


def _positive(value, name):
    """Check a finite positive real number and return it as float."""
    if isinstance(value, bool) or not isinstance(value, Real) or not np.isfinite(value):
        raise ValueError(f"{name} must be a finite positive number, got {value!r}")
    if value <= 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return float(value)



def _duplicate_pairs(rows):
    """Pairs (i, j), i < j, of exactly equal rows of a 2-D array (vectorised lexsort)."""
    if len(rows) < 2:
        return np.empty((0, 2), dtype=np.int64)
    order = np.lexsort(rows.T[::-1])
    s = rows[order]
    same = np.all(s[1:] == s[:-1], axis=1)
    k = np.flatnonzero(same)
    pairs = np.sort(np.column_stack([order[k], order[k + 1]]), axis=1)
    return pairs[np.lexsort(pairs.T[::-1])]



# --------------------------------------------------------------------------------------
# validation
# --------------------------------------------------------------------------------------


def _check_points(points):
    bad = np.flatnonzero(~np.isfinite(points).all(axis=1))
    if len(bad):
        raise ValueError(f"points {_fmt(bad)} have NaN or infinite coordinates")


def _check_triangles(points, tri):
    """Index range, degenerate and duplicate triangles, coincident and unused points."""
    n = len(points)
    if len(tri) == 0:
        raise ValueError("the lattice has no triangles")
    bad = np.flatnonzero(((tri < 0) | (tri >= n)).any(axis=1))
    if len(bad):
        raise ValueError(f"triangles {_fmt(bad)} have node indices outside [0, {n})")
    rep = (tri[:, 0] == tri[:, 1]) | (tri[:, 1] == tri[:, 2]) | (tri[:, 0] == tri[:, 2])
    if rep.any():
        raise ValueError(f"triangles {_fmt(np.flatnonzero(rep))} repeat a node")
    dup = _duplicate_pairs(points)
    if len(dup):
        raise ValueError(f"coincident points (index pairs) {_fmt(dup)}")
    unused = np.flatnonzero(np.bincount(tri.ravel(), minlength=n) == 0)
    if len(unused):
        raise ValueError(f"points {_fmt(unused)} belong to no triangle (unused points)")


def _check_duplicate_triangles(topo):
    """Two triangles on an edge with the same opposite vertex have the same three nodes."""
    e = topo.interior()
    h1, h2 = topo.he_first[e], topo.he_second[e]
    same = topo.opposite[h1] == topo.opposite[h2]
    pairs = [np.column_stack([h1[same], h2[same]])]
    # edges with more than two triangles (rare): sort their half-edges by (edge, opposite)
    many = np.flatnonzero(topo.count[topo.he_edge] > 2)
    if len(many):
        order = many[np.lexsort((topo.opposite[many], topo.he_edge[many]))]
        eq = (topo.he_edge[order[1:]] == topo.he_edge[order[:-1]]) & (
            topo.opposite[order[1:]] == topo.opposite[order[:-1]])
        pairs.append(np.column_stack([order[:-1][eq], order[1:][eq]]))
    pairs = np.concatenate(pairs)
    if len(pairs):
        pairs = np.unique(np.sort(pairs // 3, axis=1), axis=0)
        raise ValueError(f"duplicate triangles (index pairs) {_fmt(pairs)}")


def _orient(tri, topo):
    """Flip triangles so that orientation is consistent; return (triangles, n_flipped).

    Orientation is a parity problem on the dual graph: neighbours across a misoriented
    edge need opposite flips, the others equal flips. In the double cover (triangle t
    as t and t + T, misoriented edges crossing between the sheets) a connected piece is
    orientable iff t and t + T fall in different components; t is flipped iff its copy
    lies in another component than the piece's root. Each piece keeps its majority
    orientation.
    """
    n_tri = len(tri)
    e = topo.interior()
    t1, t2 = topo.he_first[e] // 3, topo.he_second[e] // 3
    cross = topo.forward[topo.he_first[e]] == topo.forward[topo.he_second[e]]
    ones = np.ones(len(e), dtype=np.int8)
    n_piece, piece = connected_components(
        coo_matrix((ones, (t1, t2)), shape=(n_tri, n_tri)), directed=False
    )
    u = np.r_[t1, t1 + n_tri]
    v = np.r_[np.where(cross, t2 + n_tri, t2), np.where(cross, t2, t2 + n_tri)]
    _, sheet = connected_components(
        coo_matrix((np.r_[ones, ones], (u, v)), shape=(2 * n_tri, 2 * n_tri)), directed=False
    )
    bad = sheet[:n_tri] == sheet[n_tri:]
    if bad.any():
        where = np.flatnonzero(piece == piece[np.flatnonzero(bad)[0]])
        raise ValueError(
            "the surface is not orientable (e.g. a Moebius strip): its connected piece "
            f"with triangles {_fmt(where)} cannot be oriented consistently"
        )
    _, root = np.unique(piece, return_index=True)
    flip = sheet[:n_tri] != sheet[root[piece]]
    n_flip = np.bincount(piece, weights=flip, minlength=n_piece)
    size = np.bincount(piece, minlength=n_piece)
    flip ^= (2 * n_flip > size)[piece]
    tri = tri.copy()
    tri[flip] = tri[flip][:, [0, 2, 1]]
    return tri, int(flip.sum())


def _validate_mesh(points, tri):
    """Validate the mesh part; return (possibly re-oriented triangles, topology)."""
    _check_points(points)
    _check_triangles(points, tri)
    topo = _Topology(tri, len(points))
    _check_duplicate_triangles(topo)
    over = np.flatnonzero(topo.count > 2)
    if len(over):
        raise ValueError(
            f"edges (node pairs) {_fmt(topo.edges[over])} are shared by more than two "
            "triangles (non-manifold mesh)"
        )
    if len(topo.misoriented()):
        tri, n_flip = _orient(tri, topo)
        warnings.warn(
            f"triangles were inconsistently oriented: flipped {n_flip} of {len(tri)} "
            "triangles (each connected piece keeps its majority orientation)",
            LatticeWarning,
            stacklevel=3,
        )
        topo = _Topology(tri, len(points))
    return tri, topo


def _validate_springs(n_nodes, springs, rest_length, stiffness, first=0):
    """Check node indices, self-springs, rest lengths and stiffnesses (indices from first)."""
    bad = np.flatnonzero(((springs < 0) | (springs >= n_nodes)).any(axis=1))
    if len(bad):
        raise ValueError(f"springs {_fmt(bad + first)} reference nodes outside [0, {n_nodes})")
    bad = np.flatnonzero(springs[:, 0] == springs[:, 1])
    if len(bad):
        raise ValueError(f"springs {_fmt(bad + first)} join a node to itself")
    for name, val in (("rest lengths", rest_length), ("stiffnesses", stiffness)):
        bad = np.flatnonzero(~(np.isfinite(val) & (val > 0)))
        if len(bad):
            raise ValueError(f"springs {_fmt(bad + first)} have non-positive or non-finite {name}")
    lo, hi = STIFFNESS_RANGE
    bad = np.flatnonzero((stiffness < lo) | (stiffness > hi))
    if len(bad):
        raise ValueError(f"springs {_fmt(bad + first)} have stiffnesses outside "
                         f"[{lo:g}, {hi:g}] (forces that far from 1 overflow or vanish when "
                         "squared): rescale the units")


def _check_triangle_inequality(topo, n_nodes, springs, rest_length, mesh):
    """Warn about triangles whose three mesh-edge rest lengths violate the triangle inequality.

    ``mesh`` (S,) bool marks the mesh-edge springs; triangles with an edge that carries no
    mesh-edge spring are not checked.
    """
    if not mesh.any():
        return
    if mesh.all() and np.array_equal(springs, topo.edges):
        length = rest_length  # the builders' case: the springs are the sorted edges
    else:
        edge_key = topo.edges[:, 0] * np.int64(n_nodes) + topo.edges[:, 1]
        key = _edge_keys(springs[mesh], n_nodes)
        pos = np.minimum(np.searchsorted(edge_key, key), len(edge_key) - 1)
        hit = edge_key[pos] == key
        length = np.full(len(edge_key), np.nan)
        length[pos[hit]] = rest_length[mesh][hit]
    lt = length[topo.he_edge.reshape(-1, 3)]
    with np.errstate(invalid="ignore"):
        broken = 2 * lt.max(axis=1) > lt.sum(axis=1)  # NaN rows compare False
    if broken.any():
        warnings.warn(
            f"rest lengths of triangles {_fmt(np.flatnonzero(broken))} violate the triangle "
            "inequality: the sheet cannot reach zero energy",
            LatticeWarning,
            stacklevel=4,
        )

