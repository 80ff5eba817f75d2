"""Periodic cells in the plane and their builders on the triangular lattice.

A :class:`PeriodicCell` is N nodes in 3-D and two in-plane lattice vectors ``L1, L2`` (the
*box*). An element (spring, hinge) that crosses the cell boundary names node *images*:
element node ``j`` sits at ``x[n_j] + s_j1 L1 + s_j2 L2`` for integer shifts ``s_j``.

The builders (:func:`equilateral_cell`, :func:`puckered_cell`, :func:`puckered_symmetric_cell`)
take lattice sites in axial coordinates (q, r), at ``(q + r / 2, r sqrt(3) / 2) a``, the same
sites as :mod:`springfem.lattices` (``q = i - floor(j / 2)``, ``r = j``), and use its
colouring. The energy of a cell and its relaxation are in :mod:`springfem.analysis.periodic`.

Examples
--------
>>> cell = equilateral_cell((2, 2))
>>> cell
PeriodicCell(4 nodes, 12 springs, 12 hinges, box 2 x 2 cells, a=1)
>>> round(cell.area() / 4, 6) == round(3**0.5 / 2, 6)
True
"""

from __future__ import annotations

from numbers import Real

import numpy as np

from springfem.lattices import SQRT3, colour, puckered_rest

__all__ = ["PeriodicCell", "equilateral_cell", "puckered_cell", "puckered_symmetric_cell", "as_box",
           "box_area"]

# Axial neighbour directions: three of the six, so that each spring is made once.
_DIRECTIONS = np.array([[1, 0], [0, 1], [-1, 1]])


# --------------------------------------------------------------------------------------
# the cell
# --------------------------------------------------------------------------------------


def _positive(value, name):
    """A finite positive real number as float; ValueError naming ``name`` otherwise."""
    real = isinstance(value, Real) and not isinstance(value, bool) and np.isfinite(value)
    if not (real and value > 0):
        wanted = "positive" if real else "a finite positive number"
        raise ValueError(f"{name} must be {wanted}, got {value!r}")
    return float(value)


def _index_array(values, shape_tail, name):
    arr = np.asarray(values)
    if arr.size == 0:
        arr = arr.reshape((0, *shape_tail))
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != tuple(shape_tail):
        raise ValueError(f"{name} must have shape (M, {', '.join(map(str, shape_tail))}), "
                         f"got {arr.shape}")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if np.any(arr != np.round(arr)):
            raise ValueError(f"{name} must contain integers")
    return np.array(arr, dtype=np.int64)


def as_box(box):
    """The box as a (2, 3) float array with zero z components.

    Parameters
    ----------
    box : array_like, shape (2, 2) or (2, 3)
        The two in-plane lattice vectors L1, L2 (units of length).

    Returns
    -------
    ndarray, shape (2, 3)

    Raises
    ------
    ValueError
        For another shape or a non-finite entry.
    """
    L = np.array(box, dtype=float)
    if L.shape == (2, 2):
        L = np.column_stack([L, np.zeros(2)])
    if L.shape != (2, 3) or not np.all(np.isfinite(L)):
        raise ValueError(f"box must be a finite (2, 2) or (2, 3) array, got shape {L.shape}")
    if np.any(L[:, 2] != 0):
        raise ValueError("the lattice vectors must lie in the plane (z components 0)")
    return L


def box_area(L):
    """Signed in-plane area (L1 x L2) . z of a box ``L`` of shape (2, 3), units length^2."""
    return float(L[0, 0] * L[1, 1] - L[0, 1] * L[1, 0])


class PeriodicCell:
    """Nodes in 3-D, two in-plane lattice vectors, and springs and hinges over node images.

    Parameters
    ----------
    nodes : array_like, shape (N, 3) or (N, 2)
        Node positions in the reference cell (units of length).
    box : array_like, shape (2, 3) or (2, 2)
        Lattice vectors L1, L2 (rows), in the plane, counter-clockwise (``(L1 x L2) . z > 0``).
    springs : array_like of int, shape (S, 2)
        Node pairs (a, b); the spring joins node a to the image ``x_b + s1 L1 + s2 L2``.
    spring_shifts : array_like of int, shape (S, 2)
        The shift ``(s1, s2)`` of node b of each spring.
    rest_length, stiffness : float or array_like, shape (S,)
        Positive rest lengths and stiffnesses.
    hinges : array_like of int, shape (H, 4), optional
        Hinges (a, b, c, d) in the convention of :mod:`springfem.elements.hinges`.
    hinge_shifts : array_like of int, shape (H, 4, 2), optional
        Shift of each hinge node (required with ``hinges``).
    triangles : array_like of int, shape (T, 3), optional
        Counter-clockwise triangles (for geometry and output only), with
    triangle_shifts : array_like of int, shape (T, 3, 2), optional
        the shift of each triangle node.
    point_data : dict of str to array_like, optional
        Per-node arrays, e.g. ``colour`` and ``apex`` (bool: the nodes that
        :func:`bulk_modulus` perturbs out of plane).
    a : float
        Lattice spacing (the typical length of the problem).
    cells : (int, int)
        How many primitive cells of the builder's lattice the box holds along L1 and L2
        (``(1, 1)`` for a hand-made cell); :func:`bulk_modulus` divides by their product.
    primitive : PeriodicCell, optional
        The primitive cell this one is made of (the builders set it when ``cells`` is not
        (1, 1)). Then point data ``motif`` (int, (N,)) and ``motif_shift`` (int, (N, 2)) say
        that node i is node ``motif[i]`` of the primitive cell shifted by
        ``motif_shift[i] @ primitive.box`` (see :meth:`tile`).
    """

    def __init__(self, nodes, box, springs, spring_shifts, rest_length, stiffness, *,
                 hinges=None, hinge_shifts=None, triangles=None, triangle_shifts=None,
                 point_data=None, a=1.0, cells=(1, 1), primitive=None):
        x = np.array(nodes, dtype=float)
        if x.ndim != 2 or x.shape[1] not in (2, 3):
            raise ValueError(f"nodes must have shape (N, 3) or (N, 2), got {x.shape}")
        if x.shape[1] == 2:
            x = np.column_stack([x, np.zeros(len(x))])
        if not np.all(np.isfinite(x)):
            raise ValueError("nodes must have finite coordinates")
        self.nodes = x
        self.box = as_box(box)
        if box_area(self.box) <= 0:
            raise ValueError("the box must be counter-clockwise with positive area "
                             "((L1 x L2) . z > 0): swap L1 and L2")
        n = len(x)
        self.springs = self._indices(springs, 2, "springs")
        S = len(self.springs)
        self.spring_shifts = _index_array(spring_shifts, (2,), "spring_shifts")
        if len(self.spring_shifts) != S:
            raise ValueError(f"spring_shifts must have shape ({S}, 2)")
        self.rest_length = self._per_spring(rest_length, "rest_length")
        self.stiffness = self._per_spring(stiffness, "stiffness")
        self_image = (self.springs[:, 0] == self.springs[:, 1]) & np.all(
            self.spring_shifts == 0, axis=1)
        if self_image.any():
            raise ValueError(f"springs {np.flatnonzero(self_image)[:10].tolist()} join a node "
                             "to itself (zero shift)")
        self.hinges, self.hinge_shifts = self._elements(hinges, hinge_shifts, 4, "hinge")
        self.triangles, self.triangle_shifts = self._elements(triangles, triangle_shifts, 3,
                                                              "triangle")
        self.point_data = {}
        for name, values in (point_data or {}).items():
            arr = np.array(values)
            if len(arr) != n:
                raise ValueError(f"point_data[{name!r}] must have length {n}")
            self.point_data[str(name)] = arr
        self.a = _positive(a, "a")
        self.cells = tuple(int(c) for c in cells)
        if len(self.cells) != 2 or min(self.cells) < 1:
            raise ValueError(f"cells must be two integers >= 1, got {cells!r}")
        if primitive is not None and not {"motif", "motif_shift"} <= set(self.point_data):
            raise ValueError("a cell with a primitive cell needs point data 'motif' and "
                             "'motif_shift'")
        self.primitive = primitive

    def _indices(self, values, m, name):
        arr = _index_array(values, (m,), name)
        bad = np.flatnonzero(((arr < 0) | (arr >= len(self.nodes))).any(axis=1))
        if len(bad):
            raise ValueError(f"{name} {bad[:10].tolist()} reference nodes outside "
                             f"[0, {len(self.nodes)})")
        return arr

    def _per_spring(self, values, name):
        arr = np.broadcast_to(np.asarray(values, dtype=float), (len(self.springs),)).copy()
        if not np.all(np.isfinite(arr) & (arr > 0)):
            raise ValueError(f"{name} must be positive and finite")
        return arr

    def _elements(self, nodes, shifts, m, name):
        if nodes is None:
            return np.zeros((0, m), dtype=np.int64), np.zeros((0, m, 2), dtype=np.int64)
        nodes = self._indices(nodes, m, f"{name}s")
        if shifts is None:
            raise ValueError(f"{name}_shifts are required with {name}s")
        shifts = _index_array(shifts, (m, 2), f"{name}_shifts")
        if len(shifts) != len(nodes):
            raise ValueError(f"{name}_shifts must have shape ({len(nodes)}, {m}, 2)")
        return nodes, shifts

    # -- sizes and geometry -----------------------------------------------------------

    @property
    def n_nodes(self):
        """Number of nodes N."""
        return len(self.nodes)

    @property
    def n_springs(self):
        """Number of springs S."""
        return len(self.springs)

    @property
    def n_hinges(self):
        """Number of hinges H."""
        return len(self.hinges)

    def area(self, box=None):
        """In-plane area ``(L1 x L2) . z`` of ``box`` (default the cell's box)."""
        return box_area(self.box if box is None else as_box(box))

    def element_nodes(self, kind):
        """``(nodes (M, m), shifts (M, m, 2))`` of ``"springs"``, ``"hinges"``, ``"triangles"``."""
        if kind == "springs":
            shifts = np.zeros((self.n_springs, 2, 2), dtype=np.int64)
            shifts[:, 1] = self.spring_shifts
            return self.springs, shifts
        if kind == "hinges":
            return self.hinges, self.hinge_shifts
        if kind == "triangles":
            return self.triangles, self.triangle_shifts
        raise ValueError(f"kind must be 'springs', 'hinges' or 'triangles', got {kind!r}")

    def images(self, x, box, nodes, shifts):
        """Positions ``x[nodes] + shifts @ box`` of node images, shape ``nodes.shape + (3,)``."""
        x = np.asarray(x, dtype=float).reshape(self.n_nodes, 3)
        return x[nodes] + shifts @ as_box(box)

    def spring_lengths(self, x=None, box=None):
        """Current length of every spring, shape (S,)."""
        x = self.nodes if x is None else x
        box = self.box if box is None else box
        xe = self.images(x, box, *self.element_nodes("springs"))
        return np.linalg.norm(xe[:, 1] - xe[:, 0], axis=1)

    def tile(self, x, box):
        """Positions and box of this cell made of copies of a primitive cell's state.

        Parameters
        ----------
        x : array_like, shape (N_primitive, 3)
            Positions of the primitive cell's nodes.
        box : array_like, shape (2, 3) or (2, 2)
            Its lattice vectors.

        Returns
        -------
        x : ndarray, shape (N, 3)
        box : ndarray, shape (2, 3)
            ``(n1 L1, n2 L2)``.
        """
        if self.primitive is None:
            raise ValueError("this cell has no primitive cell")
        L = as_box(box)
        x = np.asarray(x, dtype=float).reshape(self.primitive.n_nodes, 3)
        pd = self.point_data
        return x[pd["motif"]] + pd["motif_shift"] @ L, np.array(self.cells)[:, None] * L

    def __repr__(self):
        return (f"PeriodicCell({self.n_nodes} nodes, {self.n_springs} springs, "
                f"{self.n_hinges} hinges, box {self.cells[0]} x {self.cells[1]} cells, "
                f"a={self.a:g})")




# --------------------------------------------------------------------------------------
# builders on the triangular lattice (axial coordinates)
# --------------------------------------------------------------------------------------


def _rot60(d):
    """Axial vectors rotated by +60 degrees: (q, r) -> (-r, q + r)."""
    return np.stack([-d[..., 1], d[..., 0] + d[..., 1]], axis=-1)


def _rotm60(d):
    """Axial vectors rotated by -60 degrees: (q, r) -> (q + r, -q)."""
    return np.stack([d[..., 0] + d[..., 1], -d[..., 0]], axis=-1)


class _Supercell:
    """Lattice sites of the fundamental domain of integer axial box vectors, and reduction."""

    def __init__(self, L1, L2):
        self.M = np.array([L1, L2], dtype=np.int64).T  # columns L1, L2
        self.det = int(round(np.linalg.det(self.M)))
        if self.det <= 0:
            raise ValueError("the axial box vectors must be counter-clockwise")
        self.adj = np.array([[self.M[1, 1], -self.M[0, 1]], [-self.M[1, 0], self.M[0, 0]]])
        corners = np.array([[0, 0], L1, L2, np.add(L1, L2)])
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        q, r = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
        sites = np.column_stack([q.ravel(), r.ravel()])  # sorted by (r, q): row-major
        f = sites @ self.adj.T
        self.sites = sites[np.all((f >= 0) & (f < self.det), axis=1)]
        assert len(self.sites) == self.det
        self._key0 = lo
        self._span = hi - lo + 1
        lookup = np.full(int(np.prod(self._span)), -1, dtype=np.int64)
        lookup[self._key(self.sites)] = np.arange(len(self.sites))
        self._lookup = lookup

    def _key(self, sites):
        s = sites - self._key0
        return s[..., 1] * self._span[0] + s[..., 0]

    def reduce(self, sites):
        """(node index, shift) of axial sites of any shape (..., 2)."""
        shift = np.floor_divide(sites @ self.adj.T, self.det)
        home = sites - shift @ self.M.T
        return self._lookup[self._key(home)], shift


def _axial_cell(P1, P2, cells, a):
    """Topology of the triangular lattice on the torus spanned by ``n1 P1, n2 P2`` (axial).

    Returns (supercell, points, parts, ends, (motif, motif_shift)): parts are the keyword
    arguments of PeriodicCell for springs, hinges and triangles, ends the axial sites
    (S, 2, 2) of the springs' ends; node i's site is that of node motif[i] of the primitive
    cell (P1, P2) plus motif_shift[i] @ (P1, P2).
    """
    n1, n2 = cells
    sc = _Supercell(np.multiply(n1, P1), np.multiply(n2, P2))
    p = sc.sites
    prim = _Supercell(P1, P2)
    motif, motif_shift = prim.reduce(p)
    q, r = p[:, 0].astype(float), p[:, 1].astype(float)
    points = np.column_stack([(q + r / 2) * a, r * (SQRT3 / 2) * a, np.zeros(len(p))])
    ends = p[:, None, None, :] + np.stack([np.zeros_like(_DIRECTIONS), _DIRECTIONS], axis=1)
    ends = ends.reshape(-1, 2, 2)  # (S, 2, 2): three springs per node
    d = ends[:, 1] - ends[:, 0]
    hinge_sites = np.stack([ends[:, 0] + _rot60(d), ends[:, 0], ends[:, 1],
                            ends[:, 0] + _rotm60(d)], axis=1)
    e1, e2 = np.array([1, 0]), np.array([0, 1])
    up = np.stack([p, p + e1, p + e2], axis=1)
    down = np.stack([p + e1, p + e1 + e2, p + e2], axis=1)
    tri_sites = np.stack([up, down], axis=1).reshape(-1, 3, 2)
    springs, s_shift = sc.reduce(ends)
    hinge_nodes, h_shift = sc.reduce(hinge_sites)
    tri_nodes, t_shift = sc.reduce(tri_sites)
    parts = {"springs": springs, "spring_shifts": s_shift[:, 1] - s_shift[:, 0],
             "hinges": hinge_nodes, "hinge_shifts": h_shift - s_shift[:, :1],
             "triangles": tri_nodes, "triangle_shifts": t_shift}
    return sc, points, parts, ends, (motif, motif_shift)


def _cells(cells):
    c = tuple(cells)
    if len(c) != 2 or any(isinstance(v, bool) or int(v) != v or v < 1 for v in c):
        raise ValueError(f"cells must be two integers >= 1, got {cells!r}")
    return int(c[0]), int(c[1])


def _box(sc, a):
    """Cartesian box (2, 3) of a supercell's axial vectors."""
    L = sc.M.T.astype(float)
    return np.column_stack([(L[:, 0] + L[:, 1] / 2) * a, L[:, 1] * (SQRT3 / 2) * a,
                            np.zeros(2)])


def equilateral_cell(cells=(1, 1), a=1.0, *, k=1.0):
    """Periodic equilateral triangular lattice: ``cells[0] x cells[1]`` one-node cells.

    The box is ``L1 = n1 (1, 0) a``, ``L2 = n2 (1/2, sqrt(3)/2) a``; every spring has rest
    length ``a`` and stiffness ``k``. Point data ``colour`` (the puckered colouring, for
    reference) and ``apex`` (all False: the flat lattice needs no out-of-plane push).

    Examples
    --------
    >>> cell = equilateral_cell((3, 2))
    >>> cell.n_nodes, cell.n_springs, cell.n_hinges
    (6, 18, 18)
    """
    n1, n2 = _cells(cells)
    a = _positive(a, "a")
    sc, points, parts, _, motif = _axial_cell((1, 0), (0, 1), (n1, n2), a)
    node_colour = colour(sc.sites[:, 0] + sc.sites[:, 1] // 2, sc.sites[:, 1])
    pdata = {"colour": node_colour, "apex": np.zeros(len(points), bool), "motif": motif[0],
             "motif_shift": motif[1]}
    prim = None if (n1, n2) == (1, 1) else equilateral_cell(a=a, k=k)
    return PeriodicCell(points, _box(sc, a), rest_length=a, stiffness=_positive(k, "k"),
                        point_data=pdata, a=a, cells=(n1, n2), primitive=prim, **parts)


def puckered_cell(cells=(1, 1), a_m=1.05, a_l=1.15, rotate=True, a=1.0, *, k=1.0):
    """Periodic puckered lattice (docs/model.md) with the colouring of lattices.puckered.

    Colour ``(q - r) mod 3`` (:func:`springfem.lattices.colour`); every colour-0 node is a
    hexagon centre (apex) in a periodic lattice. Centre-to-colour-1 springs have rest length
    ``a_m a``, centre-to-colour-2 springs ``a_l a``, rim springs ``a``. Centres lie in
    columns of constant x, spacing 1.5 a; with ``rotate`` the odd columns (column 0 through
    node 0) have a_m and a_l swapped, as in :func:`springfem.lattices.puckered` (which counts
    from the patch's first column of centres: the same lattice, translated by one column).

    Primitive cells: unrotated, 3 nodes, ``L1 = (3/2, sqrt(3)/2) a``, ``L2 = (0, sqrt(3)) a``;
    rotated, 6 nodes, ``L1 = (3, 0) a`` (two columns), ``L2 = (0, sqrt(3)) a``.

    Parameters
    ----------
    cells : (int, int)
        Primitive cells along L1 and L2.
    a_m, a_l : float
        Rest lengths of the centre springs in units of ``a``.
    rotate : bool
        Swap a_m and a_l in every other column of centres.
    a, k : float
        Lattice spacing and spring stiffness.

    Examples
    --------
    >>> cell = puckered_cell(rotate=False)
    >>> cell.n_nodes, int(cell.point_data["apex"].sum()), sorted(set(cell.rest_length.tolist()))
    (3, 1, [1.0, 1.05, 1.15])
    >>> puckered_cell((2, 1)).n_nodes
    12
    """
    n1, n2 = _cells(cells)
    a, a_m, a_l = _positive(a, "a"), _positive(a_m, "a_m"), _positive(a_l, "a_l")
    P1 = (3, 0) if rotate else (1, 1)
    sc, points, parts, ends, motif = _axial_cell(P1, (-1, 2), (n1, n2), a)
    q, r = ends[..., 0], ends[..., 1]
    end_colour = colour(q + r // 2, r)  # (S, 2): the same rule as the finite lattices
    apex = end_colour == 0
    swap = rotate & (((2 * q + r) // 3) % 2 == 1)  # x = 1.5 a column (exact for colour 0)
    c = np.where(apex[:, 0], 0, 1)
    rows = np.arange(len(c))
    rest = puckered_rest(apex.any(axis=1), end_colour[rows, 1 - c], swap[rows, c], a_m, a_l, a)
    node_colour = colour(sc.sites[:, 0] + sc.sites[:, 1] // 2, sc.sites[:, 1])
    pdata = {"colour": node_colour, "apex": node_colour == 0, "motif": motif[0],
             "motif_shift": motif[1]}
    prim = None if (n1, n2) == (1, 1) else puckered_cell(a_m=a_m, a_l=a_l, rotate=rotate,
                                                         a=a, k=k)
    return PeriodicCell(points, _box(sc, a), rest_length=rest, stiffness=_positive(k, "k"),
                        point_data=pdata, a=a, cells=(n1, n2), primitive=prim, **parts)


def puckered_symmetric_cell(cells=(1, 1), a_p=1.1, a=1.0, *, k=1.0):
    """Symmetric pyramids (a_m = a_l = a_p): the unrotated 3-node puckered cell."""
    return puckered_cell(cells, a_m=a_p, a_l=a_p, rotate=False, a=a, k=k)

