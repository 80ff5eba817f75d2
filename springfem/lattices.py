"""Triangular spring lattices: the :class:`Lattice` container, its builders and mesh I/O.

A lattice is a triangle mesh (nodes and consistently oriented triangles) plus a list of
springs (node pairs with rest length and stiffness). The springs are usually the mesh
edges (``spring_kind`` 0), possibly with extra edge springs (kind 1, see
:func:`with_edge_springs`). The builders (docs/model.md): ``rows`` rows of
``cols`` nodes, node ``i`` of row ``j`` has index ``j * cols + i`` and sits at
``(i + (j mod 2) / 2, j sqrt(3) / 2) a`` with ``z = 0``; triangles are counter-clockwise
seen from +z. Such a patch has

- ``N = rows * cols`` nodes,
- ``S = rows * (cols - 1) + (rows - 1) * (2 * cols - 1)`` mesh edges (springs),
- ``T = 2 * (rows - 1) * (cols - 1)`` triangles,
- ``H = S - 2 * (rows + cols - 2)`` interior edges (hinges).

Springs of the builders are the mesh edges sorted lexicographically (the order of
:meth:`Lattice.edges`), which is the order in which :func:`random` draws its rest lengths.

Examples
--------
>>> lat = equilateral(4, 5)
>>> lat.n_nodes, lat.n_springs, lat.n_triangles, len(lat.hinges())
(20, 43, 24, 29)
>>> int(lat.boundary_nodes().sum())
14
"""

from __future__ import annotations

import os
import warnings
from numbers import Integral, Real
from pathlib import Path

import numpy as np
import scipy.sparse as sp

__all__ = [
    "Lattice",
    "LatticeWarning",
    "MESH_EDGE",
    "EDGE_SPRING",
    "equilateral",
    "random",
    "puckered",
    "puckered_symmetric",
    "puckered_equal",
    "from_mesh",
    "with_edge_springs",
    "spring_lengths",
]

MESH_EDGE = 0
"""``spring_kind`` of a spring along a mesh edge."""
EDGE_SPRING = 1
"""``spring_kind`` of an extra next-nearest-neighbour edge spring."""

SQRT3 = np.sqrt(3.0)
_BOOL_SUFFIX = ":bool"  # VTU has no bool type: to_meshio writes bools as uint8 under name+suffix
_INFO_KEY = "springfem:a"  # lattice spacing, kept in meshio.Mesh.info (not written to files)
_CELL_TYPES_OK = ("triangle", "line", "vertex")


class LatticeWarning(UserWarning):
    """A lattice is usable but suspicious (re-oriented triangles, impossible rest lengths)."""


# --------------------------------------------------------------------------------------
# small helpers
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


def _readonly(arr):
    arr.setflags(write=False)
    return arr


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


def _edge_keys(pairs, n_nodes):
    """Scalar key min * N + max of node pairs (int64; fine for N up to 3e9)."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    return lo * np.int64(n_nodes) + hi


# --------------------------------------------------------------------------------------
# topology: half-edge table of a triangle list
# --------------------------------------------------------------------------------------


class _Topology:
    """Half-edges of a triangle list, grouped by undirected edge (built once, shared).

    Half-edge ``h = 3 t + k`` of triangle ``t = (v0, v1, v2)`` runs from ``v_k`` to
    ``v_(k+1) mod 3``; its opposite vertex is ``v_(k+2) mod 3``.

    Attributes
    ----------
    edges : (E, 2) int64, unique edges (lo, hi), sorted lexicographically.
    count : (E,) number of triangles on each edge.
    he_first : (E,) first half-edge of each edge (in sorted order), ``he_second`` the next
        one (-1 where ``count == 1``).
    he_edge : (3T,) edge index of each half-edge.
    forward : (3T,) bool, half-edge runs from the lower to the higher node index.
    opposite : (3T,) vertex opposite each half-edge.
    """

    def __init__(self, triangles, n_nodes):
        src = triangles.ravel()
        dst = triangles[:, [1, 2, 0]].ravel()
        self.opposite = triangles[:, [2, 0, 1]].ravel()
        self.forward = src < dst
        lo, hi = np.where(self.forward, src, dst), np.where(self.forward, dst, src)
        key = lo * np.int64(n_nodes) + hi
        order = np.argsort(key)  # the order within an edge does not matter
        ks = key[order]
        start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
        self.count = np.diff(np.r_[start, len(ks)])
        self.edges = np.column_stack(np.divmod(ks[start], np.int64(n_nodes)))
        self.he_first = order[start]
        nxt = np.minimum(start + 1, len(order) - 1)
        self.he_second = np.where(self.count >= 2, order[nxt], -1)
        self.he_edge = np.empty(len(order), dtype=np.int64)
        self.he_edge[order] = np.repeat(np.arange(len(start)), self.count)
        self._hinges = None

    def interior(self):
        """Indices of edges shared by exactly two triangles."""
        return np.flatnonzero(self.count == 2)

    def misoriented(self):
        """Interior edges whose two triangles traverse them in the same direction."""
        e = self.interior()
        return e[self.forward[self.he_first[e]] == self.forward[self.he_second[e]]]

    def hinges(self):
        """(H, 4) rows (a, b, c, d): triangles (a, b, c) and (d, c, b), b < c, sorted by edge."""
        if self._hinges is None:
            self._hinges = _readonly(self._make_hinges())
        return self._hinges

    def _make_hinges(self):
        e = self.interior()
        h1, h2 = self.he_first[e], self.he_second[e]
        fwd = self.forward[h1]  # h1 runs b -> c (b < c): it belongs to triangle (a, b, c)
        a = np.where(fwd, self.opposite[h1], self.opposite[h2])
        d = np.where(fwd, self.opposite[h2], self.opposite[h1])
        return np.column_stack([a, self.edges[e, 0], self.edges[e, 1], d])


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
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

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


def _check_triangle_inequality(topo, n_nodes, springs, rest_length, spring_kind):
    """Warn about triangles whose three mesh-edge rest lengths violate the triangle inequality.

    Triangles with an edge that carries no mesh-edge spring are not checked.
    """
    mesh = spring_kind == MESH_EDGE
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


# --------------------------------------------------------------------------------------
# the Lattice container
# --------------------------------------------------------------------------------------


class Lattice:
    """A triangle mesh with springs: the geometry every springfem model is built on.

    Parameters
    ----------
    points : array_like, shape (N, 3) or (N, 2)
        Node positions (float64; a missing z is set to 0).
    triangles : array_like of int, shape (T, 3)
        Triangles, consistently oriented (re-oriented with a :class:`LatticeWarning` if
        not, when the surface is orientable).
    springs : array_like of int, shape (S, 2)
        Node pairs joined by springs.
    rest_length, stiffness : float or array_like, shape (S,)
        Per-spring rest length and stiffness (scalars are broadcast), positive.
    spring_kind : array_like of int, shape (S,), optional
        0 (:data:`MESH_EDGE`) for springs along mesh edges, 1 (:data:`EDGE_SPRING`) for
        extra edge springs. Defaults to all 0.
    point_data : dict of str to array_like, optional
        Per-node arrays of shape (N,) or (N, k), e.g. ``row`` and ``col``.
    a : float
        Lattice spacing.
    validate : bool
        Run the checks below (vectorised; about a second per million nodes). Any failure
        raises ``ValueError`` naming the offending indices: NaN/Inf coordinates,
        coincident points (exact equality), points in no triangle, triangle indices out of
        range or repeated, duplicate triangles, an edge in more than two triangles, a
        non-orientable surface, springs with invalid nodes, self-springs, non-positive or
        non-finite rest lengths or stiffnesses. Triangles whose mesh-edge rest lengths
        break the triangle inequality give a :class:`LatticeWarning`.

    Attributes
    ----------
    points : (N, 3) float64
    triangles : (T, 3) int64, read-only
    springs : (S, 2) int64, read-only
    rest_length, stiffness : (S,) float64
    spring_kind : (S,) int8
    point_data : dict of str to ndarray
    a : float

    Examples
    --------
    >>> lat = Lattice([[0, 0], [1, 0], [0.5, 0.8]], [[0, 1, 2]], [[0, 1], [1, 2], [0, 2]],
    ...               rest_length=1.0, stiffness=1.0)
    >>> lat
    Lattice(3 nodes, 3 springs (3 mesh edges, 0 extra), 1 triangles, a=1)
    >>> lat.boundary_nodes().all()
    np.True_
    """

    def __init__(
        self,
        points,
        triangles,
        springs,
        rest_length,
        stiffness,
        spring_kind=None,
        point_data=None,
        a=1.0,
        validate=True,
    ):
        points = _as_points(points)
        triangles = _as_index_array(triangles, 3, "triangles")
        topo = None
        if validate:
            triangles, topo = _validate_mesh(points, triangles)
        self._set(points, triangles, springs, rest_length, stiffness, spring_kind,
                  point_data, a, topo)
        if validate:
            self._validate_springs()

    # -- construction helpers --------------------------------------------------------

    def _set(self, points, triangles, springs, rest_length, stiffness, spring_kind,
             point_data, a, topo):
        """Store the arrays (shape checks only); ``topo`` may be None (built lazily)."""
        n = len(points)
        self.points = points
        self.triangles = _readonly(triangles)
        self.springs = _readonly(_as_index_array(springs, 2, "springs"))
        s = len(self.springs)
        self.rest_length = _per_spring(rest_length, s, "rest_length")
        self.stiffness = _per_spring(stiffness, s, "stiffness")
        kind = MESH_EDGE if spring_kind is None else spring_kind
        self.spring_kind = _per_spring(kind, s, "spring_kind", dtype=np.int8)
        self.point_data = {}
        for name, values in (point_data or {}).items():
            arr = np.array(values)
            if arr.ndim not in (1, 2) or len(arr) != n:
                raise ValueError(
                    f"point_data[{name!r}] must have shape ({n},) or ({n}, k), got {arr.shape}"
                )
            self.point_data[str(name)] = arr
        self.a = _positive(a, "a")
        self._topo = topo

    def _validate_springs(self):
        _validate_springs(self.n_nodes, self.springs, self.rest_length, self.stiffness)
        _check_triangle_inequality(self._topology(), self.n_nodes, self.springs,
                                   self.rest_length, self.spring_kind)

    def _derive(self, points=None, springs=None, rest_length=None, stiffness=None,
                spring_kind=None):
        """A new Lattice sharing this one's triangles and topology caches, no validation."""
        self._topology()  # build it now so that both share it
        new = Lattice.__new__(Lattice)
        new._set(
            self.points.copy() if points is None else points,
            self.triangles,
            self.springs if springs is None else springs,
            self.rest_length if rest_length is None else rest_length,
            self.stiffness if stiffness is None else stiffness,
            self.spring_kind if spring_kind is None else spring_kind,
            {k: v.copy() for k, v in self.point_data.items()},
            self.a,
            self._topo,
        )
        return new

    def _topology(self):
        if self._topo is None:
            self._topo = _Topology(self.triangles, self.n_nodes)
        return self._topo

    # -- sizes -----------------------------------------------------------------------

    @property
    def n_nodes(self):
        """Number of nodes N."""
        return len(self.points)

    @property
    def n_springs(self):
        """Number of springs S (mesh edges and extra springs)."""
        return len(self.springs)

    @property
    def n_triangles(self):
        """Number of triangles T."""
        return len(self.triangles)

    # -- topology --------------------------------------------------------------------

    def edges(self):
        """Unique mesh edges.

        Returns
        -------
        ndarray of int64, shape (E, 2)
            Node pairs (lo, hi) with lo < hi, sorted lexicographically.
        """
        return self._topology().edges.copy()

    def hinges(self):
        """Pairs of triangles sharing an edge (cached).

        Returns
        -------
        ndarray of int64, shape (H, 4), read-only
            One row (a, b, c, d) per interior edge b-c with b < c, sorted by (b, c).
            Triangle 1 is (a, b, c) and triangle 2 is (d, c, b), both in the lattice's
            orientation, so their normals are ``(x_b - x_a) x (x_c - x_a)`` and
            ``(x_c - x_d) x (x_b - x_d)``; for a flat counter-clockwise sheet both point to +z.
        """
        return self._topology().hinges()

    def neighbour_count(self):
        """Number of mesh-edge neighbours of each node, shape (N,)."""
        return np.bincount(self._topology().edges.ravel(), minlength=self.n_nodes)

    def boundary_nodes(self):
        """Nodes on a boundary edge (an edge of a single triangle), shape (N,) bool.

        For the triangular-lattice builders these are exactly the nodes with fewer than
        six neighbours; for general meshes (e.g. a node of degree 5 inside a disk) the
        two notions differ and this one is topological.
        """
        topo = self._topology()
        mask = np.zeros(self.n_nodes, dtype=bool)
        mask[topo.edges[topo.count == 1].ravel()] = True
        return mask

    # -- copies and I/O --------------------------------------------------------------

    def copy(self, points=None):
        """A new Lattice with the same topology and spring data, optionally other points.

        Parameters
        ----------
        points : array_like, shape (N, 3), optional
            Node positions of the copy (default: a copy of ``self.points``). Only the shape
            and finiteness are checked.
        """
        if points is not None:
            points = _as_points(points)
            if len(points) != self.n_nodes:
                raise ValueError(f"points must have shape ({self.n_nodes}, 3), got {points.shape}")
            _check_points(points)
        return self._derive(points=points)

    def to_meshio(self):
        """Convert to a ``meshio.Mesh``.

        Cells are ``[("triangle", triangles), ("line", springs)]`` with cell data
        ``rest_length``, ``stiffness`` and ``spring_kind`` (zeros on the triangle block),
        plus the point data. Bool point data is stored as uint8 under the name with suffix
        ``":bool"`` (VTU has no bool type); :func:`from_mesh` restores it. The spacing
        ``a`` is kept in ``mesh.info`` (in memory only: files do not store it).
        """
        import meshio

        zeros = np.zeros(self.n_triangles)
        point_data = {}
        for name, arr in self.point_data.items():
            if arr.dtype == bool:
                point_data[name + _BOOL_SUFFIX] = arr.astype(np.uint8)
            else:
                point_data[name] = arr.copy()
        return meshio.Mesh(
            self.points.copy(),
            [("triangle", np.array(self.triangles)), ("line", np.array(self.springs))],
            point_data=point_data,
            cell_data={
                "rest_length": [zeros, self.rest_length.copy()],
                "stiffness": [zeros.copy(), self.stiffness.copy()],
                "spring_kind": [zeros.astype(np.int8), self.spring_kind.copy()],
            },
            info={_INFO_KEY: self.a},
        )

    def __repr__(self):
        extra = int(np.count_nonzero(self.spring_kind != MESH_EDGE))
        return (
            f"Lattice({self.n_nodes} nodes, {self.n_springs} springs "
            f"({self.n_springs - extra} mesh edges, {extra} extra), "
            f"{self.n_triangles} triangles, a={self.a:g})"
        )


# --------------------------------------------------------------------------------------
# builders
# --------------------------------------------------------------------------------------


def _check_grid(rows, cols):
    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, Integral) or v < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
    return int(rows), int(cols)


def _grid_triangles(rows, cols):
    """Counter-clockwise triangles of the offset-row patch, two per cell, row by row."""
    jj, ii = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    n = (jj * cols + ii).ravel()
    odd = (jj % 2 == 1).ravel()
    # even rows: row j+1 is shifted right, so the up triangle's apex is node i of row j+1
    up = np.column_stack([n, n + 1, n + cols + odd])
    down = np.column_stack([n + ~odd, n + cols + 1, n + cols])
    return np.stack([up, down], axis=1).reshape(-1, 3)


def _grid_springs(rows, cols):
    """Mesh edges of the patch, sorted lexicographically (the order of Lattice.edges)."""
    n = np.arange(rows * cols)
    j, i = np.divmod(n, cols)
    odd, below_top = j % 2 == 1, j < rows - 1
    # higher neighbours of node n, in increasing index order
    other = np.column_stack([n + 1, n + cols - 1, n + cols, n + cols + 1])
    ok = np.column_stack([
        i < cols - 1,
        below_top & ~odd & (i >= 1),
        below_top,
        below_top & odd & (i < cols - 1),
    ])
    return np.column_stack([np.broadcast_to(n[:, None], ok.shape)[ok], other[ok]])


def _grid(rows, cols, a):
    """Points, triangles, springs and (row, col) point data of a rows x cols patch."""
    rows, cols = _check_grid(rows, cols)
    a = _positive(a, "a")
    j, i = np.divmod(np.arange(rows * cols), cols)
    points = np.column_stack([(i + 0.5 * (j % 2)) * a, j * (SQRT3 / 2) * a, np.zeros(len(i))])
    return points, _grid_triangles(rows, cols), _grid_springs(rows, cols), {"row": j, "col": i}


def equilateral(rows, cols, a=1.0, *, k=1.0):
    """Triangular lattice whose springs (the mesh edges) all have rest length ``a``.

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    a : float
        Lattice spacing (and rest length).
    k : float
        Spring stiffness.

    Returns
    -------
    Lattice
        Flat, at zero energy; ``N = rows cols``, ``S = rows (cols - 1) + (rows - 1)(2 cols - 1)``,
        ``T = 2 (rows - 1)(cols - 1)``; point data ``row``, ``col``.

    Examples
    --------
    >>> equilateral(3, 3).rest_length[:3]
    array([1., 1., 1.])
    """
    points, tri, springs, pdata = _grid(rows, cols, a)
    return Lattice(points, tri, springs, float(a), _positive(k, "k"), point_data=pdata, a=a)


def random(rows, cols, spread=0.1, seed=0, a=1.0, *, k=1.0):
    """Triangular lattice with random rest lengths ``a (1 + spread u)``, u ~ U[-0.5, 0.5].

    One u is drawn per spring, in spring order, from ``np.random.default_rng(seed)``.

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    spread : float
        Relative width of the distribution, ``0 <= spread < 2`` (rest lengths stay positive).
    seed : int or numpy.random.Generator or None
        Seed for ``np.random.default_rng``.
    a : float
        Lattice spacing.
    k : float
        Spring stiffness.

    Examples
    --------
    >>> lat = random(4, 4, spread=0.1, seed=1)
    >>> bool(np.all(np.abs(lat.rest_length - 1) <= 0.05))
    True
    """
    if isinstance(spread, bool) or not isinstance(spread, Real) or not 0 <= spread < 2:
        raise ValueError(f"spread must be a number with 0 <= spread < 2, got {spread!r}")
    points, tri, springs, pdata = _grid(rows, cols, a)
    u = np.random.default_rng(seed).uniform(-0.5, 0.5, len(springs))
    return Lattice(points, tri, springs, a * (1 + spread * u), _positive(k, "k"),
                   point_data=pdata, a=a)


def _colour(i, j):
    """Proper 3-colouring (q - r) mod 3 with axial q = i - floor(j / 2), r = j."""
    return (i - j // 2 - j) % 3


def spring_lengths(springs, x):
    """Lengths (S,) of springs (S, 2) at positions x (N, 3)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    return np.linalg.norm(x[springs[:, 1]] - x[springs[:, 0]], axis=1)


def _puckered_rest(on_centre, rim_colour, swapped, a_m, a_l, a):
    """Rest lengths of the puckered rule: centre-to-colour-1 a_m, to colour 2 a_l (swapped in
    rotated columns), rim-rim 1, all times ``a``; arrays over springs."""
    medium = (rim_colour == 1) != swapped
    return np.where(on_centre, np.where(medium, a_m, a_l), 1.0) * a


def puckered(rows, cols, a_m=1.05, a_l=1.15, rotate=True, a=1.0, *, k=1.0):
    """Puckered lattice: hexagon centres with alternating lengthened springs.

    Nodes are coloured ``(q - r) mod 3`` (axial q = i - floor(j/2), r = j; node (0, 0) has
    colour 0; plain ``(i - j) mod 3`` would not be a proper colouring). Colour-0 nodes
    with six neighbours are apexes (hexagon centres); all other nodes form the rims.
    Centre-to-colour-1 springs get rest length ``a_m a``, centre-to-colour-2 springs
    ``a_l a``, rim-rim springs ``a``. Centres lie in columns of constant x (spacing 1.5a);
    numbering the columns from the one of smallest x (index 0), with ``rotate=True`` the
    odd columns have a_m and a_l swapped (the pattern rotated by 60 degrees).

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    a_m, a_l : float
        Rest lengths of the centre-to-colour-1 and centre-to-colour-2 springs, in units
        of ``a``. Use ``a_m = a_l`` for the symmetric pyramid (:func:`puckered_symmetric`)
        and ``a_m = a_l = 1`` for the all-equal sheet (:func:`puckered_equal`).
    rotate : bool
        Swap the assignment in every other column of centres; False gives the unrotated
        pattern (one pyramid per periodic cell).
    a : float
        Lattice spacing.
    k : float
        Spring stiffness.

    Returns
    -------
    Lattice
        Point data ``row``, ``col``, ``colour`` (int64) and ``apex`` (bool).

    Examples
    --------
    >>> lat = puckered(5, 5)
    >>> int(lat.point_data["apex"].sum()), sorted(set(lat.rest_length.round(2).tolist()))
    (3, [1.0, 1.05, 1.15])
    """
    a_m, a_l = _positive(a_m, "a_m"), _positive(a_l, "a_l")
    points, tri, springs, pdata = _grid(rows, cols, a)
    i, j = pdata["col"], pdata["row"]
    colour = _colour(i, j)
    nbrs = np.bincount(springs.ravel(), minlength=len(points))
    apex = (colour == 0) & (nbrs == 6)
    swap = np.zeros(len(points), dtype=bool)
    if rotate and apex.any():
        column = (2 * (i - j // 2) + j) // 3  # x = 1.5 a column; exact for colour 0
        swap = apex & ((column - column[apex].min()) % 2 == 1)
    centre = np.where(apex[springs[:, 0]], springs[:, 0], springs[:, 1])
    rim = np.where(apex[springs[:, 0]], springs[:, 1], springs[:, 0])
    rest = _puckered_rest(apex[springs].any(axis=1), colour[rim], swap[centre], a_m, a_l, a)
    pdata.update(colour=colour, apex=apex)
    return Lattice(points, tri, springs, rest, _positive(k, "k"), point_data=pdata, a=a)


def puckered_symmetric(rows, cols, a_p=1.1, a=1.0, *, k=1.0):
    """Symmetric pyramids: all six centre springs have rest length ``a_p a`` (a_m = a_l)."""
    return puckered(rows, cols, a_m=a_p, a_l=a_p, rotate=False, a=a, k=k)


def puckered_equal(rows, cols, a=1.0, *, k=1.0):
    """The puckered colouring with all rest lengths ``a`` (a_m = a_l = 1): a flat control."""
    return puckered(rows, cols, a_m=1.0, a_l=1.0, rotate=False, a=a, k=k)


# --------------------------------------------------------------------------------------
# meshes from files
# --------------------------------------------------------------------------------------


def _read_mesh(mesh_or_path):
    """Return (meshio.Mesh, path or None)."""
    import meshio

    if isinstance(mesh_or_path, meshio.Mesh):
        return mesh_or_path, None
    path = Path(os.fspath(mesh_or_path))
    if not path.is_file():
        raise FileNotFoundError(2, "mesh file not found", str(path))
    import contextlib
    import sys

    with warnings.catch_warnings(), contextlib.redirect_stdout(sys.stderr):
        # meshio 5.3 on numpy 2 overflows while sniffing ASCII STL headers (harmless); it
        # prints its failed format guesses to stdout and calls sys.exit when it gives up.
        warnings.filterwarnings("ignore", "overflow encountered", RuntimeWarning)
        try:
            return meshio.read(path), path
        except SystemExit:
            raise ValueError(f"meshio cannot read {path}") from None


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


def from_mesh(mesh_or_path, rest_length="current", stiffness=1.0, *, a=None, merge_points=None):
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
    if not tri_blocks:
        raise ValueError(f"the mesh has no triangle cells (cell types: {sorted(set(types))})")
    points = _as_points(mesh.points)
    triangles = np.concatenate([mesh.cells[b].data for b in tri_blocks]).astype(np.int64)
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

    triangles, topo = _validate_mesh(points, triangles)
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
        e = topo.edges
        a = info.get(_INFO_KEY) or float(np.median(
            np.linalg.norm(points[e[:, 0]] - points[e[:, 1]], axis=1)))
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


# --------------------------------------------------------------------------------------
# extra edge springs
# --------------------------------------------------------------------------------------


def with_edge_springs(lattice, ratio=0.1, reference=None, k=None, *, max_distance=1.9):
    """Join boundary nodes to their second shell by extra springs.

    A pair of nodes gets a spring of kind :data:`EDGE_SPRING` when

    - the two nodes are at graph distance 2 along the mesh edges (they share a neighbour
      and are not joined by an edge),
    - at least one of them is a boundary node (:meth:`Lattice.boundary_nodes`), and
    - they are closer than ``max_distance * a`` in the lattice's own geometry
      (``lattice.points``, its flat or reference state).

    On a triangular lattice these are exactly the pairs at distance sqrt(3) a that touch
    the boundary, whether or not the rhombus of two triangles between them lies in the
    sheet (along a zig-zag side, a node and the node two rows above it are joined too);
    the straight-line pairs at distance 2 a are left out. Their rest lengths are their
    lengths in ``reference``, so they add no frustration there.

    Parameters
    ----------
    lattice : Lattice
    ratio : float
        Stiffness of the new springs relative to ``k``.
    reference : Lattice or array_like, shape (N, 3), optional
        Positions that define the rest lengths (default: ``lattice.points``), e.g. the
        relaxed reference state.
    k : float, optional
        Reference stiffness; default the mean stiffness of the mesh-edge springs.
    max_distance : float
        Largest pair distance, in units of the lattice spacing ``a``, measured in
        ``lattice.points``.

    Returns
    -------
    Lattice
        A new lattice: the old springs followed by the new ones, sorted by node pair.

    Examples
    --------
    >>> lat = with_edge_springs(equilateral(4, 4))
    >>> lat
    Lattice(16 nodes, 55 springs (33 mesh edges, 22 extra), 18 triangles, a=1)
    """
    ratio = _positive(ratio, "ratio")
    if k is None:
        mesh = lattice.stiffness[lattice.spring_kind == MESH_EDGE]
        if len(mesh) == 0:
            raise ValueError("the lattice has no mesh-edge springs: pass k explicitly")
        k = float(mesh.mean())
    k = _positive(k, "k")
    if reference is None:
        ref = lattice.points
    else:
        ref = _as_points(reference.points if isinstance(reference, Lattice) else reference)
        if len(ref) != lattice.n_nodes:
            raise ValueError(f"reference must have shape ({lattice.n_nodes}, 3), got {ref.shape}")
        _check_points(ref)

    max_distance = _positive(max_distance, "max_distance")
    n = lattice.n_nodes
    key = _second_shell_keys(lattice, max_distance * lattice.a)
    key = key[~np.isin(key, _edge_keys(lattice.springs, n))]  # not joined already
    new = np.column_stack(np.divmod(key, np.int64(n)))
    rest = np.linalg.norm(ref[new[:, 0]] - ref[new[:, 1]], axis=1)
    out = lattice._derive(
        springs=np.concatenate([lattice.springs, new]),
        rest_length=np.r_[lattice.rest_length, rest],
        stiffness=np.r_[lattice.stiffness, np.full(len(new), ratio * k)],
        spring_kind=np.r_[lattice.spring_kind, np.full(len(new), EDGE_SPRING, dtype=np.int8)],
    )
    _validate_springs(n, new, rest, out.stiffness[lattice.n_springs:], lattice.n_springs)
    return out


def _second_shell_keys(lattice, max_length):
    """Sorted pair keys (:func:`_edge_keys`) of the rule of :func:`with_edge_springs`."""
    n = lattice.n_nodes
    e = lattice.edges()
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                        shape=(n, n)).tocsr()
    two = sp.triu(adj @ adj, k=1).tocoo()
    pairs = np.column_stack([two.row, two.col]).astype(np.int64)
    boundary = lattice.boundary_nodes()
    pairs = pairs[boundary[pairs].any(axis=1)]
    x = lattice.points
    pairs = pairs[np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1) < max_length]
    key = np.unique(_edge_keys(pairs, n))
    return key[~np.isin(key, _edge_keys(e, n))]

colour = _colour  # public name
puckered_rest = _puckered_rest  # public name
