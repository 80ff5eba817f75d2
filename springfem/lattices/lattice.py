"""The :class:`Lattice` container: a triangle mesh with springs, and its spring kinds.

A lattice is a triangle mesh (nodes and consistently oriented triangles) plus a list of
springs (node pairs with rest length and stiffness). The springs are usually the mesh
edges (``spring_kind`` :data:`MESH_EDGE`), possibly with extra edge springs
(:data:`EDGE_SPRING`, see :func:`springfem.lattices.with_edge_springs`).
"""

from __future__ import annotations

import meshio
import numpy as np

from .snapshot import BOOL_SUFFIX as _BOOL_SUFFIX
from .topology import _readonly, _Topology
from .validation import (
    _as_index_array,
    _as_points,
    _check_points,
    _check_triangle_inequality,
    _per_spring,
    _positive,
    _validate_mesh,
    _validate_springs,
)

__all__ = ["Lattice", "MESH_EDGE", "EDGE_SPRING", "spring_lengths"]

MESH_EDGE = 0
"""``spring_kind`` of a spring along a mesh edge."""
EDGE_SPRING = 1
"""``spring_kind`` of an extra next-nearest-neighbour edge spring."""

_INFO_KEY = "springfem:a"  # lattice spacing, kept in meshio.Mesh.info (not written to files)


def spring_lengths(springs, x):
    """Lengths (S,) of springs (S, 2) at positions x (N, 3)."""
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    return np.linalg.norm(x[springs[:, 1]] - x[springs[:, 0]], axis=1)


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
    saved_bending : dict or None
        The :class:`~springfem.energy.model.Model` bending keywords (``bending``, ``C`` and
        ``offset``, or ``k_theta`` and ``theta0``) of the state a lattice was read from,
        when :func:`springfem.lattices.from_mesh` read a file springfem wrote with a model;
        ``Model(lat, **lat.saved_bending)`` has the energy of that state. None otherwise.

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
        self.saved_bending = None

    def _validate_springs(self):
        _validate_springs(self.n_nodes, self.springs, self.rest_length, self.stiffness)
        _check_triangle_inequality(self._topology(), self.n_nodes, self.springs,
                                   self.rest_length, self.spring_kind == MESH_EDGE)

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
        new.saved_bending = self.saved_bending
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

        The rule of :func:`springfem.lattices.boundary_nodes` (which also flags nodes in no
        triangle; a validated lattice has none), from the cached topology. For the
        triangular-lattice builders these are exactly the nodes with fewer than six
        neighbours; for general meshes (e.g. a node of degree 5 inside a disk) the two
        notions differ and this one is topological.
        """
        return self._topology().boundary(self.n_nodes)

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

    def to_pyvista(self, x=None):
        """The surface and the springs as two ``pyvista.PolyData`` (pyvista must be installed).

        Parameters
        ----------
        x : array_like, shape (N, 3) or (3N,), optional
            Node positions; default ``self.points``.

        Returns
        -------
        surface : pyvista.PolyData
            The triangles at ``x``, with the lattice's ``point_data`` and, when ``x`` is
            given, ``displacement`` (``x - points``).
        springs : pyvista.PolyData
            The springs as lines (in spring order) at ``x``, with cell data
            ``rest_length``, ``stiffness``, ``spring_kind`` and ``strain``
            (``(L - l) / l``, L the length at ``x``).

        Examples
        --------
        >>> from springfem.lattices import equilateral
        >>> surface, springs = equilateral(3, 3).to_pyvista()
        >>> surface.n_cells, springs.n_cells, sorted(springs.cell_data)
        (8, 16, ['rest_length', 'spring_kind', 'stiffness', 'strain'])
        """
        import pyvista as pv

        xs = self.points if x is None else np.asarray(x, dtype=float).reshape(-1, 3)
        if xs.shape != self.points.shape:
            raise ValueError(f"x must have shape ({self.n_nodes}, 3) or ({3 * self.n_nodes},), "
                             f"got {np.shape(x)}")
        tri = np.column_stack([np.full(self.n_triangles, 3), self.triangles]).ravel()
        surface = pv.PolyData(xs.copy(), faces=tri)
        for name, arr in self.point_data.items():
            surface.point_data[name] = arr
        if x is not None:
            surface.point_data["displacement"] = xs - self.points
        lines = np.column_stack([np.full(self.n_springs, 2), self.springs]).ravel()
        springs = pv.PolyData(xs.copy(), lines=lines)
        springs.cell_data["rest_length"] = self.rest_length
        springs.cell_data["stiffness"] = self.stiffness
        springs.cell_data["spring_kind"] = self.spring_kind
        springs.cell_data["strain"] = spring_lengths(self.springs, xs) / self.rest_length - 1
        return surface, springs

    def __repr__(self):
        extra = int(np.count_nonzero(self.spring_kind != MESH_EDGE))
        return (
            f"Lattice({self.n_nodes} nodes, {self.n_springs} springs "
            f"({self.n_springs - extra} mesh edges, {extra} extra), "
            f"{self.n_triangles} triangles, a={self.a:g})"
        )

