"""Periodic cells in the plane: relaxation with fixed or free lattice vectors, bulk modulus.

A :class:`PeriodicCell` is N nodes in 3-D and two in-plane lattice vectors ``L1, L2`` (the
*box*). An element (spring, hinge) that crosses the cell boundary names node *images*:
element node ``j`` sits at ``x[n_j] + s_j1 L1 + s_j2 L2`` for integer shifts ``s_j``.

:class:`PeriodicProblem` treats every distinct (node, shift) pair of the elements as a
*virtual node*. The ordinary :class:`~springfem.assembly.Assembler` assembles E, g_v and H_v
over the virtual nodes; a constant sparse Jacobian ``J`` maps the cell unknowns ``u`` (free
node coordinates, then the box unknowns) to the virtual positions, which are linear in ``u``,
so ``g = J^T g_v`` and ``H = J^T H_v J`` exactly (no curvature term). ``H`` lives on a pattern
built once; each evaluation maps ``H_v.data`` to ``H.data`` with one sparse product.

Unknowns. Node ``pin`` (default 0) is held, which removes the three translations. With
``box="free"`` three box unknowns ``w`` follow the node coordinates:
``L1 = L1_0 + w0 e1``, ``L2 = L2_0 + w1 e1 + w2 e2`` with ``e1 = L1_0 / |L1_0|`` and
``e2 = z x e1``: every in-plane deformation of the box except its rotation (which, with the
translations, is a zero mode), the box staying in the plane.

Pressure. ``E + P A`` with ``A = (L1 x L2) . z`` the area of the cell: its gradient and
Hessian with respect to ``w`` enter the problem (A is bilinear in ``w``).

The builders (:func:`equilateral_cell`, :func:`puckered_cell`, :func:`puckered_symmetric_cell`)
take lattice sites in axial coordinates (q, r), at ``(q + r / 2, r sqrt(3) / 2) a``, the same
sites as :mod:`springfem.lattices` (``q = i - floor(j / 2)``, ``r = j``), and use its
colouring. :func:`bulk_modulus` measures K = A d^2E/dA^2 both by uniform in-plane strains and
by the pressure response (docs/model.md), starting a supercell from its primitive
cell's ground state, tiled; :func:`elastic_constants` gives the same moduli in linear response
from the Hessian. Measured (k = a = 1, 2 x 2 cells stretched by 0 to 0.3 %, both routes,
relative error <= 3e-5): equilateral sqrt(3)/2, symmetric puckered sqrt(3)/6, unrotated
puckered 0.26112; the rotated puckered cell is orthotropic, so the routes differ: 0.12853
(isotropic strain) and 0.05935 (pressure).

Examples
--------
>>> cell = equilateral_cell((2, 2))
>>> cell
PeriodicCell(4 nodes, 12 springs, 12 hinges, box 2 x 2 cells, a=1)
>>> round(cell.area() / 4, 6) == round(3**0.5 / 2, 6)
True
>>> res = relax_cell(cell, box="free")
>>> bool(res.converged), res.energy < 1e-20
(True, True)
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from springfem import linalg
from springfem.assembly import Assembler, Term
from springfem.elements import bars, hinges
from springfem.lattices import SQRT3, _positive
from springfem.lattices import colour as _colour
from springfem.lattices import puckered_rest as _puckered_rest

__all__ = [
    "PeriodicCell",
    "PeriodicProblem",
    "equilateral_cell",
    "puckered_cell",
    "puckered_symmetric_cell",
    "relax_cell",
    "ground_start",
    "find_ground_state",
    "bulk_modulus",
    "elastic_constants",
    "apex_heights",
    "PeriodicWarning",
    "run_bulk_modulus_scene",
    "BOX_MODES",
    "ROUTES",
]

#: Values of ``box`` in :class:`PeriodicProblem` and :func:`relax_cell`.
BOX_MODES = ("fixed", "free")
#: Values of ``route`` in :func:`bulk_modulus`.
ROUTES = ("strain", "pressure", "both")

#: Relative rms residual of a fit above which :func:`bulk_modulus` halves its range (and
#: warns).
FIT_WARNING = 1e-2
#: How many times :func:`bulk_modulus` halves its strain range at most, by default.
MAX_HALVINGS = 3

# Axial neighbour directions: three of the six, so that each spring is made once.
_DIRECTIONS = np.array([[1, 0], [0, 1], [-1, 1]])


# --------------------------------------------------------------------------------------
# the cell
# --------------------------------------------------------------------------------------


class PeriodicWarning(UserWarning):
    """A periodic measurement ran but its result is suspicious (e.g. a non-quadratic fit)."""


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


def _as_box(box):
    """The box as a (2, 3) float array with zero z components."""
    L = np.array(box, dtype=float)
    if L.shape == (2, 2):
        L = np.column_stack([L, np.zeros(2)])
    if L.shape != (2, 3) or not np.all(np.isfinite(L)):
        raise ValueError(f"box must be a finite (2, 2) or (2, 3) array, got shape {L.shape}")
    if np.any(L[:, 2] != 0):
        raise ValueError("the lattice vectors must lie in the plane (z components 0)")
    return L


def _area(L):
    """Signed in-plane area (L1 x L2) . z of a box (2, 3)."""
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
        self.box = _as_box(box)
        if _area(self.box) <= 0:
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
        return _area(self.box if box is None else _as_box(box))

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
        return x[nodes] + shifts @ _as_box(box)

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
        L = _as_box(box)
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
    colour = _colour(sc.sites[:, 0] + sc.sites[:, 1] // 2, sc.sites[:, 1])
    pdata = {"colour": colour, "apex": np.zeros(len(points), bool), "motif": motif[0],
             "motif_shift": motif[1]}
    prim = None if (n1, n2) == (1, 1) else equilateral_cell(a=a, k=k)
    return PeriodicCell(points, _box(sc, a), rest_length=a, stiffness=_positive(k, "k"),
                        point_data=pdata, a=a, cells=(n1, n2), primitive=prim, **parts)


def puckered_cell(cells=(1, 1), a_m=1.05, a_l=1.15, rotate=True, a=1.0, *, k=1.0):
    """Periodic puckered lattice (docs/model.md) with the colouring of lattices.puckered.

    Colour ``(q - r) mod 3`` (:func:`springfem.lattices._colour`); every colour-0 node is a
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
    colour = _colour(q + r // 2, r)  # (S, 2): the same rule as the finite lattices
    apex = colour == 0
    swap = rotate & (((2 * q + r) // 3) % 2 == 1)  # x = 1.5 a column (exact for colour 0)
    c = np.where(apex[:, 0], 0, 1)
    rows = np.arange(len(c))
    rest = _puckered_rest(apex.any(axis=1), colour[rows, 1 - c], swap[rows, c], a_m, a_l, a)
    node_colour = _colour(sc.sites[:, 0] + sc.sites[:, 1] // 2, sc.sites[:, 1])
    pdata = {"colour": node_colour, "apex": node_colour == 0, "motif": motif[0],
             "motif_shift": motif[1]}
    prim = None if (n1, n2) == (1, 1) else puckered_cell(a_m=a_m, a_l=a_l, rotate=rotate,
                                                         a=a, k=k)
    return PeriodicCell(points, _box(sc, a), rest_length=rest, stiffness=_positive(k, "k"),
                        point_data=pdata, a=a, cells=(n1, n2), primitive=prim, **parts)


def puckered_symmetric_cell(cells=(1, 1), a_p=1.1, a=1.0, *, k=1.0):
    """Symmetric pyramids (a_m = a_l = a_p): the unrotated 3-node puckered cell."""
    return puckered_cell(cells, a_m=a_p, a_l=a_p, rotate=False, a=a, k=k)


# --------------------------------------------------------------------------------------
# the problem solvers minimise
# --------------------------------------------------------------------------------------


def _ragged_pairs(first_i, count_i, first_j, count_j):
    """For every e, all (p, q) with p in first_i[e] + range(count_i[e]), same for q."""
    n_pairs = count_i * count_j
    e = np.repeat(np.arange(len(n_pairs)), n_pairs)
    start = np.concatenate([[0], np.cumsum(n_pairs)[:-1]])
    t = np.arange(int(n_pairs.sum())) - start[e]
    return e, first_i[e] + t // count_j[e], first_j[e] + t % count_j[e]


class PeriodicProblem:
    """A periodic cell's energy over its unknowns: what :func:`springfem.newton.newton` minimises.

    Same protocol as :class:`springfem.constraints.Problem`: ``n``, ``scale``,
    ``evaluate(u, order) -> (E, g, H)`` and ``full(u)`` (node positions); also
    :meth:`box` and :meth:`area`.

    Parameters
    ----------
    cell : PeriodicCell
    x0 : array_like, shape (N, 3), optional
        Positions at ``u = 0`` (default the cell's nodes).
    box0 : array_like, shape (2, 3) or (2, 2), optional
        Lattice vectors at ``u = 0`` (default the cell's box).
    box : {"fixed", "free"}
        Hold the lattice vectors, or add the three box unknowns ``w`` (module docstring).
    pressure : float
        ``P`` of the term ``P A`` (units of k; energy per area). It can be changed later
        through the attribute ``pressure``; with ``box="fixed"`` it only shifts the energy.
    pin : int or None
        Node held at its position (removes the translations); None keeps all nodes free
        (the solvers' shift floor copes with the three zero modes).
    bending : {None, "paper", "dihedral"}
        Hinge energy as in :class:`springfem.Model`, with its ``C``, ``k_theta``, ``theta0``
        and ``offset`` (defaults ``k a^2 / 3000``, ``1e-3 k a^2``, the angles at ``x0``, 1.1).

    Attributes
    ----------
    n : int
        Number of unknowns: ``3 N - 3`` (pinned) plus 3 for a free box.
    n_virtual : int
        Number of virtual nodes (distinct node images used by the elements).
    J : scipy.sparse.csr_matrix, shape (3 n_virtual, n)
        The constant map from unknowns to virtual positions.
    """

    def __init__(self, cell, x0=None, box0=None, *, box="fixed", pressure=0.0, pin=0,
                 bending=None, C=None, k_theta=None, theta0=None, offset=1.1):
        if box not in BOX_MODES:
            raise ValueError(f"box must be one of {BOX_MODES}, got {box!r}")
        self.cell = cell
        N = cell.n_nodes
        self.x_base = np.array(cell.nodes if x0 is None else x0, dtype=float).reshape(N, 3)
        if not np.all(np.isfinite(self.x_base)):
            raise ValueError("x0 must be finite")
        self.box_base = _as_box(cell.box if box0 is None else box0)
        if _area(self.box_base) <= 0:
            raise ValueError("box0 must have positive area")
        self.box_mode = box
        self.pressure = float(pressure)
        if pin is not None and not 0 <= int(pin) < N:
            raise ValueError(f"pin must be a node index in [0, {N}) or None, got {pin!r}")
        self.pin = None if pin is None else int(pin)
        free = np.ones((N, 3), dtype=bool)
        if self.pin is not None:
            free[self.pin] = False
        self._free = np.flatnonzero(free.ravel())
        self.n_box = 3 if box == "free" else 0
        self.n = len(self._free) + self.n_box
        self.scale = float(np.median(cell.rest_length)) if cell.n_springs else cell.a
        self._box_basis()
        terms = self._terms(bending, C, k_theta, theta0, offset)
        self.assembler = Assembler(self.n_virtual, terms)
        self._build_jacobian()
        self._build_pattern()

    # -- construction -----------------------------------------------------------------

    def _box_basis(self):
        """B (2, 3, n_box): dL_i/dw, the box unknowns of the module docstring."""
        L1 = self.box_base[0]
        e1 = L1 / np.linalg.norm(L1)
        e2 = np.array([-e1[1], e1[0], 0.0])
        B = np.zeros((2, 3, self.n_box))
        if self.n_box:
            B[0, :, 0] = e1
            B[1, :, 1] = e1
            B[1, :, 2] = e2
        self.B = B

    def _terms(self, bending, C, k_theta, theta0, offset):
        cell = self.cell
        groups = [cell.element_nodes("springs")]
        if bending is not None:
            if bending not in ("paper", "dihedral"):
                raise ValueError(f"bending must be None, 'paper' or 'dihedral', got {bending!r}")
            groups.append(cell.element_nodes("hinges"))
        N = cell.n_nodes
        home = np.column_stack([np.arange(N), np.zeros((N, 2), dtype=np.int64)])
        keys = [home] + [np.concatenate([n[..., None], s], axis=-1).reshape(-1, 3)
                         for n, s in groups]
        uniq, inverse = np.unique(np.concatenate(keys), axis=0, return_inverse=True)
        inverse = inverse.ravel()
        self.virtual_node, self.virtual_shift = uniq[:, 0], uniq[:, 1:].astype(float)
        self.n_virtual = len(uniq)
        sizes = np.cumsum([len(k) for k in keys])
        vs = [inverse[sizes[i]:sizes[i + 1]].reshape(len(g[0]), -1) for i, g in enumerate(groups)]
        terms = [Term("bars", vs[0], bars.evaluate, (cell.stiffness, cell.rest_length))]
        k_ref = float(np.mean(cell.stiffness)) if cell.n_springs else 1.0
        self.bending = bending
        if bending == "paper":
            self.C = k_ref * cell.a**2 / 3000 if C is None else float(C)
            terms.append(Term("paper hinges", vs[1], hinges.paper_evaluate, (self.C,),
                              {"offset": float(offset)}))
        elif bending == "dihedral":
            self.k_theta = 1e-3 * k_ref * cell.a**2 if k_theta is None else k_theta
            if theta0 is None:
                xv = self._virtual_positions(self.x_base, self.box_base)
                theta0 = hinges.dihedral_angle(xv[vs[1]]) if len(vs[1]) else 0.0
            theta0 = np.broadcast_to(np.asarray(theta0, dtype=float), (len(vs[1]),))
            terms.append(Term("dihedral hinges", vs[1], hinges.dihedral_evaluate,
                              (self.k_theta, theta0)))
        return terms

    def _virtual_positions(self, x, L):
        return x[self.virtual_node] + self.virtual_shift @ L

    def _build_jacobian(self):
        """J (3 n_virtual, n): unit entries for node coordinates, shifts times B for the box."""
        nv, N = self.n_virtual, self.cell.n_nodes
        col = np.full(3 * N, -1, dtype=np.int64)
        col[self._free] = np.arange(len(self._free))
        rows = np.arange(3 * nv)
        pcol = col[(3 * self.virtual_node[:, None] + np.arange(3)).ravel()]
        ok = pcol >= 0
        r, c, v = [rows[ok]], [pcol[ok]], [np.ones(int(ok.sum()))]
        if self.n_box:
            # dX_v / dw = s1 B[0] + s2 B[1], shape (nv, 3, n_box)
            D = np.einsum("vi,icb->vcb", self.virtual_shift, self.B).reshape(3 * nv, -1)
            rr, bb = np.nonzero(D)
            r.append(rr)
            c.append(len(self._free) + bb)
            v.append(D[rr, bb])
        J = sp.csr_matrix((np.concatenate(v), (np.concatenate(r), np.concatenate(c))),
                          shape=(3 * nv, self.n))
        J.sum_duplicates()
        J.sort_indices()
        self.J = J
        self._JT = J.T.tocsr()

    def _build_pattern(self):
        """Pattern of H = J^T H_v J and the sparse map M with H.data = M @ H_v.data."""
        a, J, n = self.assembler, self.J, self.n
        nnz_v = a.nnz
        vrow = np.repeat(np.arange(a.shape[0]), np.diff(a.indptr))
        vcol = a.indices.astype(np.int64)
        count = np.diff(J.indptr)
        e, p, q = _ragged_pairs(J.indptr[vrow], count[vrow], J.indptr[vcol], count[vcol])
        ra, cb = J.indices[p].astype(np.int64), J.indices[q].astype(np.int64)
        w = J.data[p] * J.data[q]
        diag = np.arange(n, dtype=np.int64) * (n + 1)
        bi = len(self._free) + np.arange(self.n_box)
        box_keys = (bi[:, None] * n + bi[None, :]).ravel()
        keys = np.unique(np.concatenate([ra * n + cb, diag, box_keys]))
        rows = keys // n
        self.indices = (keys - rows * n).astype(np.int32)
        self.indptr = np.searchsorted(rows, np.arange(n + 1)).astype(np.int32)
        self.nnz = len(keys)
        pos = np.searchsorted(keys, ra * n + cb)
        self._map = sp.csr_matrix((w, (pos, e)), shape=(self.nnz, nnz_v))
        self._box_pos = np.searchsorted(keys, box_keys)

    # -- the protocol -------------------------------------------------------------------

    def _split(self, u):
        u = np.asarray(u, dtype=float)
        if u.shape != (self.n,):
            raise ValueError(f"u must have shape ({self.n},), got {u.shape}")
        if not np.all(np.isfinite(u)):
            raise ValueError("u must be finite")
        x = self.x_base.copy().ravel()
        x[self._free] += u[:len(self._free)]
        L = self.box_base + self.B @ u[len(self._free):]
        return x.reshape(-1, 3), L

    def full(self, u):
        """Node positions (N, 3) for unknowns ``u``."""
        return self._split(u)[0]

    def box(self, u):
        """Lattice vectors (2, 3) for unknowns ``u``."""
        return self._split(u)[1]

    def area(self, u):
        """Cell area ``(L1 x L2) . z`` for unknowns ``u``."""
        return _area(self.box(u))

    def area_derivatives(self, u):
        """Gradient (n_box,) and Hessian (n_box, n_box) of the area w.r.t. the box unknowns."""
        L = self.box(u)
        gL = np.array([[L[1, 1], -L[1, 0], 0.0], [-L[0, 1], L[0, 0], 0.0]])
        HL = np.zeros((2, 3, 2, 3))
        HL[0, 0, 1, 1] = HL[1, 1, 0, 0] = 1.0
        HL[0, 1, 1, 0] = HL[1, 0, 0, 1] = -1.0
        B = self.B.reshape(6, -1)
        return B.T @ gL.ravel(), B.T @ HL.reshape(6, 6) @ B

    def evaluate(self, u, order=2):
        """Energy ``E + P A``, gradient (n,) and Hessian (CSR n x n) up to ``order``."""
        x, L = self._split(u)
        E, gv, Hv = self.assembler.evaluate(self._virtual_positions(x, L), order)
        P = self.pressure
        E += P * _area(L)
        g = H = None
        if order >= 1:
            g = self._JT @ gv
        if order >= 2:
            data = self._map @ Hv.data
            H = sp.csr_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))
        if self.n_box and P and order >= 1:
            gA, HA = self.area_derivatives(u)
            g[len(self._free):] += P * gA
            if H is not None:
                H.data[self._box_pos] += P * HA.ravel()
        return E, g, H


# --------------------------------------------------------------------------------------
# relaxation
# --------------------------------------------------------------------------------------


def relax_cell(cell, box="fixed", *, x0=None, box0=None, pressure=0.0, pin=0, backend=None,
               gtol=1e-10, maxiter=1000, problem=None, **problem_options):
    """Relax a periodic cell with trust-region Newton (:func:`springfem.newton.newton`).

    Parameters
    ----------
    cell : PeriodicCell
    box : {"fixed", "free"}
        Hold the lattice vectors, or relax them too (except their rotation).
    x0, box0 : array_like, optional
        Start positions (N, 3) and lattice vectors; default the cell's.
    pressure : float
        Minimise ``E + P A`` (units of k); meaningful with ``box="free"``.
    pin : int or None
        Node held in place (removes the translations).
    backend : {"cholmod", "scipy"}, optional
        Sparse factorisation; default cholmod when installed.
    gtol, maxiter : float, int
        Newton's stopping rule (gradient max-norm, units of k a) and iteration limit.
    problem : PeriodicProblem, optional
        Reuse this problem (its base state is replaced by ``x0``, ``box0``): saves the
        pattern build when relaxing the same cell many times.
    **problem_options
        ``bending``, ``C``, ``k_theta``, ``theta0``, ``offset`` of :class:`PeriodicProblem`.

    Returns
    -------
    springfem.result.RelaxResult
        As :func:`springfem.relax` (``x`` the positions (N, 3), ``energy`` = E + P A), plus
        ``box`` (2, 3), ``area``, ``pressure``, ``spring_energy`` (E without P A) and
        ``problem``.
    """
    from springfem.newton import DirectSubproblem, newton

    backend = linalg.direct_backend(backend)
    if problem is not None and problem.box_mode != box:
        raise ValueError(f"problem has box={problem.box_mode!r}, not {box!r}")
    if problem is None:
        problem = PeriodicProblem(cell, x0, box0, box=box, pressure=pressure, pin=pin,
                                  **problem_options)
    else:
        problem.x_base = np.array(cell.nodes if x0 is None else x0, dtype=float).reshape(-1, 3)
        problem.box_base = _as_box(cell.box if box0 is None else box0)
        problem.pressure = float(pressure)
    sub = DirectSubproblem(linalg.make_factor(backend))
    # The bulk modulus is the response of the flat cell (docs/model.md): under
    # compression that branch is a saddle against buckling, and it is the one wanted.
    res = newton(problem, np.zeros(problem.n), sub, gtol=gtol, maxiter=maxiter,
                 method="newton", backend=backend, escape_saddles=False)
    L = problem.box(res.u)
    A = _area(L)
    res.update(box=L, area=A, pressure=problem.pressure,
               spring_energy=float(res.energy - problem.pressure * A), problem=problem)
    return res


def ground_start(cell, noise=1e-3, pop=0.02, seed=0):
    """Start of the ground-state search: apexes lifted by ``pop a`` plus seeded z noise.

    The noise (rms ``noise a``) goes on the nodes of point data ``apex`` (every node when the
    cell has none). With point data ``motif`` (the builders'), every node gets the value drawn
    for its site in the primitive cell, so the start is periodic with the primitive cell
    (the way down from the flat saddle may still break that periodicity: hence the tiling
    of :func:`find_ground_state`).

    Returns
    -------
    ndarray, shape (N, 3)
    """
    x = np.array(cell.nodes, dtype=float)
    pd = cell.point_data
    mask = np.asarray(pd["apex"], dtype=bool) if "apex" in pd else np.ones(cell.n_nodes, bool)
    motif = np.asarray(pd["motif"]) if "motif" in pd else np.arange(cell.n_nodes)
    z = np.random.default_rng(seed).standard_normal(int(motif.max()) + 1)[motif]
    x[:, 2] += mask * (pop + noise * z) * cell.a
    return x


def find_ground_state(cell, *, noise=1e-3, pop=0.02, seed=0, from_primitive=True, **options):
    """Relax positions and box from :func:`ground_start`: the cell's zero-stress state.

    With ``from_primitive`` and a cell made of primitive cells (``cell.primitive``), the
    primitive cell is relaxed and its state tiled (:meth:`PeriodicCell.tile`), then relaxed
    again in the full cell. Relaxing a supercell from flat directly may break the periodicity
    on the way down from the flat saddle and end in another zero-energy state (the 2 x 2
    unrotated puckered cell does: area per cell 2.443 instead of 2.472 a^2).

    Parameters
    ----------
    cell : PeriodicCell
    noise, pop, seed
        See :func:`ground_start`.
    from_primitive : bool
        Start from the tiled primitive state when the cell has a primitive cell.
    **options
        Options of :func:`relax_cell` (``backend``, ``gtol``, ``maxiter``, bending).

    Returns
    -------
    RelaxResult
        Of :func:`relax_cell` with ``box="free"``; ``nit`` counts both relaxations.
    """
    prim = cell.primitive if from_primitive else None
    if prim is None:
        return relax_cell(cell, "free", x0=ground_start(cell, noise, pop, seed), **options)
    first = relax_cell(prim, "free", x0=ground_start(prim, noise, pop, seed), **options)
    x0, box0 = cell.tile(first.x, first.box)
    res = relax_cell(cell, "free", x0=x0, box0=box0, **options)
    res.update(nit=res.nit + first.nit, converged=res.converged and first.converged,
               primitive_result=first)
    return res


def elastic_constants(cell, x=None, box=None, *, backend=None, **problem_options):
    """Linear-response elastic constants of a relaxed cell, from its Hessian.

    With the inside relaxed (the Schur complement of the node block of the free-box
    Hessian), the energy of a small uniform strain is ``1/2 A eps^T C eps`` with
    ``eps = (e_xx, e_yy, gamma_xy)`` (Voigt, engineering shear, lab frame). The two bulk
    moduli follow: ``K_strain = (C11 + C22 + 2 C12) / 4`` (isotropic strain, what the strain
    route of :func:`bulk_modulus` measures) and ``K_pressure = 1 / (S11 + S22 + 2 S12)``,
    ``S = C^-1`` (the box shape free, what the pressure route measures). They agree when the
    cell is elastically isotropic (any 3-fold symmetric lattice).

    Parameters
    ----------
    cell : PeriodicCell
    x, box : array_like, optional
        A stationary state (default the cell's nodes and box).
    backend : {"cholmod", "scipy"}, optional
    **problem_options
        Bending options of :class:`PeriodicProblem`.

    Returns
    -------
    dict
        ``C`` (3, 3) in units of k, ``K_strain``, ``K_pressure``, ``area``.

    Raises
    ------
    springfem.linalg.NotPositiveDefinite
        If the node block of the Hessian is indefinite (the state is not a minimum).
    """
    pr = PeriodicProblem(cell, x, box, box="free", **problem_options)
    H = pr.evaluate(np.zeros(pr.n), 2)[2].tocsr()
    nx = pr.n - pr.n_box
    Hxx = H[:nx, :nx].tocsr()
    Hxx.sort_indices()
    Hxw = H[:nx, nx:].toarray()
    factor = linalg.make_factor(linalg.direct_backend(backend))
    # the tiny shift regularises zero modes the box does not couple to (flat z motions)
    factor.factor(Hxx, 1e-12 * float(np.max(np.abs(Hxx.diagonal()), initial=1.0)))
    S = H[nx:, nx:].toarray() - Hxw.T @ factor.solve(Hxw)
    S = 0.5 * (S + S.T)
    L = pr.box_base
    Linv = np.linalg.inv(L[:, :2])
    T = np.empty((3, pr.n_box))
    for j in range(pr.n_box):
        D = (Linv @ pr.B[:, :2, j]).T  # dL_i = D L_i
        T[:, j] = D[0, 0], D[1, 1], D[0, 1] + D[1, 0]
    Ti = np.linalg.inv(T)
    A0 = _area(L)
    C = Ti.T @ S @ Ti / A0
    compliance = np.linalg.inv(C)
    return {"C": C, "K_strain": float((C[0, 0] + C[1, 1] + 2 * C[0, 1]) / 4),
            "K_pressure": float(1 / compliance[:2, :2].sum()), "area": A0}


def _scaled(x, box, factor, pin):
    """Positions and box scaled uniformly in the plane about node ``pin``."""
    x = np.array(x, dtype=float)
    origin = x[0 if pin is None else pin, :2].copy()
    x[:, :2] = origin + factor * (x[:, :2] - origin)
    return x, factor * np.asarray(box, dtype=float)


def _fit(t, y, degree=2):
    """Least-squares polynomial y(t): (coefficients c0, c1, ..., relative rms residual)."""
    c = np.polynomial.polynomial.polyfit(t, y, degree)
    res = y - np.polynomial.polynomial.polyval(t, c)
    span = np.ptp(y)
    rel = float(np.sqrt(np.mean(res**2)) / span) if span > 0 else 0.0
    return c, rel


def _sampled_changes(max_strain, n_points, tension_only):
    """Relative area changes d_i of the fits and the polynomial degree (see bulk_modulus)."""
    if tension_only:  # area changes in [0, d_max]; a cubic fit keeps the curvature exact
        return np.linspace(0.0, (1 + max_strain) ** 2 - 1, int(n_points)), 3
    d_max = 1 - (1 - max_strain) ** 2  # |strain| <= max_strain on both sides
    return np.linspace(-d_max, d_max, int(n_points)), 2  # the cubic term drops out


def _strain_route(cell, ground, d, degree, opts):
    """E(A) at areas A0 (1 + d_i), inside relaxed with the box fixed; K = A0 d^2E/dA^2."""
    xg, Lg = ground.x, ground.box
    A0 = _area(Lg)
    fixed, E, runs = None, [], []
    for di in d:
        x0, L0 = _scaled(xg, Lg, np.sqrt(1 + di), 0)
        r = relax_cell(cell, "fixed", x0=x0, box0=L0, problem=fixed, **opts)
        fixed = r.problem
        runs.append(r)
        E.append(r.spring_energy)
    c, residual = _fit(A0 * d, np.array(E), degree)
    return {"K_strain": float(2 * c[2] * A0), "fit_residual_strain": residual,
            "strain_areas": (A0 * (1 + d)).tolist(),
            "strain_energies": [float(e) for e in E]}, runs


def _pressure_route(cell, ground, d, degree, K_est, opts):
    """A(P) minimising E + P A over positions and box; K = -A0 / (dA/dP) at P = 0."""
    if not (np.isfinite(K_est) and K_est > 0):
        K_est = float(np.mean(cell.stiffness))
    P = -d * K_est  # P < 0 stretches
    A, runs = [], []
    for Pi in P:
        r = relax_cell(cell, "free", x0=ground.x, box0=ground.box, pressure=Pi,
                       problem=ground.problem, **opts)
        runs.append(r)
        A.append(r.area)
    c, residual = _fit(P, np.array(A), degree)
    return {"K_pressure": float(-_area(ground.box) / c[1]), "fit_residual_pressure": residual,
            "pressures": P.tolist(), "pressure_areas": [float(v) for v in A]}, runs


def bulk_modulus(cell, route="both", max_strain=3e-3, n_points=7, *, tension_only=True,
                 halvings=MAX_HALVINGS, noise=1e-3, pop=0.02, seed=0, backend=None, gtol=1e-10,
                 maxiter=1000, ground=None, **problem_options):
    """Bulk modulus K of a periodic cell by uniform strains and/or by pressure.

    1. Ground state (:func:`find_ground_state`): relax positions and box (``box="free"``,
       node 0 pinned) from the cell's nodes with the apexes (point data ``apex``; every node
       if the cell has none) lifted by ``pop a`` plus seeded out-of-plane noise of rms
       ``noise a``, so that all apexes pop to the same side; a cell of several primitive
       cells starts from its primitive cell's ground state, tiled.
    2. ``route="strain"``: areas ``A_i = A0 (1 + d_i)``, ``d_i`` evenly spaced for in-plane
       strains from 0 to ``+max_strain`` (stretching only, the default) or symmetric about 0
       with ``|strain| <= max_strain`` (``tension_only=False``); the box is scaled by
       ``sqrt(1 + d_i)``, positions with it as the start; relax the inside with the box
       fixed; fit ``E(A)`` with a polynomial about ``A0`` (a cubic for stretched states, a
       quadratic for symmetric ones, whose cubic term drops out of the curvature) and take
       ``K = A0 d^2E/dA^2`` at ``A0``.
    3. ``route="pressure"``: minimise ``E + P A`` over positions and box for ``n_points``
       pressures ``P_i = -K_est d_i`` (``K_est`` the linear-response pressure modulus of
       :func:`elastic_constants`, so the area changes match the strain route's); fit
       ``A(P)`` the same way and take ``K = -A0 / (dA/dP)`` at ``P = 0``.
    4. When a fit's relative rms residual exceeds ``FIT_WARNING`` (1e-2), the response is not
       smooth over the range (typically the cell left the ground state's branch: it buckled),
       so both routes are repeated with ``max_strain`` halved, at most ``halvings`` times;
       every halving is reported by a :class:`PeriodicWarning` line, and by
       ``max_strain_used`` and ``strain_ranges`` in the result. A fit still not smooth at the
       last range warns too.

    The two routes agree for elastically isotropic cells (all 3-fold symmetric lattices:
    equilateral, symmetric and unrotated puckered). The rotated puckered cell is
    orthotropic: isotropic strain measures ``(C11 + C22 + 2 C12) / 4``, pressure
    ``1 / (S11 + S22 + 2 S12)``; both are in ``elastic_constants`` too.

    Stretching only follows the reference study (strains 0 to +0.3 %): compression can make
    a supercell leave the ground state's branch (it buckles along a soft mode a smaller cell
    cannot represent; the larger the cell, the smaller the strain that does it; the
    unrotated puckered 2 x 2 cell does beyond about 0.2 %).

    Parameters
    ----------
    cell : PeriodicCell
    route : {"strain", "pressure", "both"}
    max_strain : float
        Largest in-plane strain (strain route; also sets the pressure range), before any
        halving.
    n_points : int
        Points of each fit (>= 4 stretching only, >= 3 with ``tension_only=False``, where an
        odd number includes the ground state itself).
    tension_only : bool
        True (default): stretched states only. False: compressions too, symmetrically.
    halvings : int
        Largest number of times the range is halved when a fit is not smooth (0: never).
    noise, pop, seed : float, float, int
        Start of the ground-state search (see 1.).
    backend, gtol, maxiter
        As :func:`relax_cell`.
    ground : RelaxResult, optional
        A ground state from :func:`relax_cell` with ``box="free"`` to start from (skips 1.).
    **problem_options
        Bending options of :class:`PeriodicProblem` (default: springs only).

    Returns
    -------
    dict
        ``K_strain``, ``K_pressure`` (units of k; None for a route not run),
        ``area`` (the box's area ``A0`` at the ground state), ``area_per_cell``
        (``A0 / (n1 n2)``, per primitive cell), ``ground_energy`` (of the whole box),
        ``fit_residual`` (the largest relative rms residual of the fits run at the range
        used), ``fit_residual_strain``, ``fit_residual_pressure``, ``max_strain_used`` (the
        range of the reported fits), ``strain_ranges`` (``[max_strain, fit_residual]`` of
        every range tried, in order), the fitted points (``strain_areas``,
        ``strain_energies``, ``pressures``, ``pressure_areas``), ``K_strain_linear``,
        ``K_pressure_linear`` and ``elastic_constants`` (3 x 3 list) from
        :func:`elastic_constants` at the ground state, ``converged`` (every relaxation),
        ``n_relax``, ``n_nodes``, ``n_springs``, ``cells``, and the ground state ``x``
        (N, 3) and ``box`` (2, 3).

    Examples
    --------
    >>> out = bulk_modulus(equilateral_cell(), route="both", n_points=4)
    >>> [round(out[key] / (3**0.5 / 2), 4) for key in ("K_strain", "K_pressure")]
    [1.0, 1.0]
    >>> out["max_strain_used"]
    0.003
    """
    if route not in ROUTES:
        raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
    if not (np.isfinite(max_strain) and 0 < max_strain < 0.1):
        raise ValueError(f"max_strain must be in (0, 0.1), got {max_strain!r}")
    if int(n_points) != n_points or n_points < 3 + bool(tension_only):
        raise ValueError(f"n_points must be an integer >= {3 + bool(tension_only)}, "
                         f"got {n_points!r}")
    if int(halvings) != halvings or halvings < 0:
        raise ValueError(f"halvings must be an integer >= 0, got {halvings!r}")
    opts = {"backend": backend, "gtol": gtol, "maxiter": maxiter, **problem_options}
    if ground is None:
        ground = find_ground_state(cell, noise=noise, pop=pop, seed=seed, **opts)
    runs = [ground]
    try:
        lin = elastic_constants(cell, ground.x, ground.box, backend=backend, **problem_options)
    except linalg.NotPositiveDefinite:
        lin = {"C": np.full((3, 3), np.nan), "K_strain": np.nan, "K_pressure": np.nan}
    strain, tried = float(max_strain), []
    for attempt in range(int(halvings) + 1):
        d, degree = _sampled_changes(strain, n_points, tension_only)
        out = {"K_strain": None, "K_pressure": None, "fit_residual_strain": None,
               "fit_residual_pressure": None}
        if route in ("strain", "both"):
            fit, r = _strain_route(cell, ground, d, degree, opts)
            out.update(fit)
            runs += r
        if route in ("pressure", "both"):
            fit, r = _pressure_route(cell, ground, d, degree, lin["K_pressure"], opts)
            out.update(fit)
            runs += r
        residual = max(v for v in (out["fit_residual_strain"], out["fit_residual_pressure"])
                       if v is not None)
        tried.append([strain, residual])
        if residual <= FIT_WARNING or attempt == halvings:
            break
        warnings.warn(f"bulk_modulus: relative fit residual {residual:.2g} at max_strain "
                      f"{strain:.3g}: the response is not smooth (the cell probably left the "
                      f"ground state's branch); halving the range to {strain / 2:.3g}",
                      PeriodicWarning, stacklevel=2)
        strain /= 2
    if residual > FIT_WARNING:
        warnings.warn(f"bulk_modulus: relative fit residual {residual:.2g} at max_strain "
                      f"{strain:.3g}: the response is not quadratic, the cell probably left "
                      "the ground state's branch (buckled); try a smaller max_strain",
                      PeriodicWarning, stacklevel=2)
    n_cells = cell.cells[0] * cell.cells[1]
    out.update(K_strain_linear=lin["K_strain"], K_pressure_linear=lin["K_pressure"],
               elastic_constants=lin["C"].tolist(), area=_area(ground.box),
               area_per_cell=_area(ground.box) / n_cells,
               ground_energy=float(ground.spring_energy), fit_residual=residual,
               max_strain_used=strain, strain_ranges=tried,
               converged=all(r.converged for r in runs), n_relax=len(runs),
               n_nodes=cell.n_nodes, n_springs=cell.n_springs, cells=list(cell.cells),
               x=ground.x, box=ground.box)
    return out


# --------------------------------------------------------------------------------------
# measurements and the scene entry point
# --------------------------------------------------------------------------------------


def apex_heights(cell, x=None, box=None):
    """Signed distance of every apex to the least-squares plane of its spring neighbours.

    Parameters
    ----------
    cell : PeriodicCell
        With point data ``apex``.
    x, box : array_like, optional
        Positions (N, 3) and lattice vectors (default the cell's).

    Returns
    -------
    nodes : ndarray of int, shape (n_apex,)
        The apex nodes.
    heights : ndarray, shape (n_apex,)
        Distance to the least-squares plane of the (six) neighbours, positive above it
        (the plane's normal is taken with a non-negative z component).

    Examples
    --------
    >>> cell = puckered_symmetric_cell()
    >>> g = find_ground_state(cell)
    >>> nodes, h = apex_heights(cell, g.x, g.box)
    >>> nodes.tolist(), round(float(h[0]), 6) == round((1.1**2 - 1) ** 0.5, 6)
    ([0], True)
    """
    x = cell.nodes if x is None else np.asarray(x, dtype=float).reshape(-1, 3)
    box = cell.box if box is None else box
    apex = np.asarray(cell.point_data["apex"], dtype=bool)
    xe = cell.images(x, box, *cell.element_nodes("springs"))
    d = xe[:, 1] - xe[:, 0]
    # (apex, neighbour position relative to it) over both ends of every spring
    ends = [(cell.springs[:, 0], d, apex[cell.springs[:, 0]]),
            (cell.springs[:, 1], -d, apex[cell.springs[:, 1]])]
    who = np.concatenate([i[m] for i, _, m in ends])
    rel = np.concatenate([r[m] for _, r, m in ends])
    nodes, group, count = np.unique(who, return_inverse=True, return_counts=True)
    c = np.zeros((len(nodes), 3))
    np.add.at(c, group, rel)
    c /= count[:, None]
    r = rel - c[group]
    M = np.zeros((len(nodes), 3, 3))
    np.add.at(M, group, r[:, :, None] * r[:, None, :])
    normal = np.linalg.eigh(M)[1][:, :, 0]  # least-variance direction of each neighbourhood
    normal *= np.where(normal[:, 2] < 0, -1.0, 1.0)[:, None]
    return nodes, -np.einsum("ij,ij->i", c, normal)


def _scene_cell(lat, k):
    typ = lat.get("type", "equilateral")
    cells = lat.get("cells", (1, 1))
    a = lat.get("a", 1.0)
    if typ == "equilateral":
        return equilateral_cell(cells, a=a, k=k)
    if typ == "puckered":
        return puckered_cell(cells, a_m=lat.get("a_m", 1.05), a_l=lat.get("a_l", 1.15),
                             rotate=lat.get("rotate", True), a=a, k=k)
    raise ValueError(f"[lattice] type: periodic cells exist for 'equilateral' and 'puckered', "
                     f"not {typ!r}")


def run_bulk_modulus_scene(scene):
    """Run the ``bulk-modulus`` protocol of a resolved scene; return its JSON dict.

    Parameters
    ----------
    scene : dict
        Resolved tables (absent keys take the defaults shown):

        - ``lattice``: ``type`` (``"equilateral"`` or ``"puckered"``), ``periodic = true``
          (required), ``cells = [1, 1]`` (primitive cells along L1, L2), ``a = 1.0``; for
          puckered ``a_m = 1.05``, ``a_l = 1.15``, ``rotate = true`` (the symmetric cell is
          ``a_m = a_l, rotate = false``). ``rows`` / ``cols`` are not used.
        - ``energy``: ``k = 1.0``, ``bending = "none"`` (``"paper"`` with ``C`` or
          ``"dihedral"`` with ``k_theta`` are passed on); ``edge_springs`` must be 0.
        - ``protocol``: ``type = "bulk-modulus"``, ``route = "both"``
          (``"strain"``, ``"pressure"``), ``max_strain = 3e-3``, ``n_points = 7``,
          ``tension_only = true`` (``false``: compressions too; see :func:`bulk_modulus`).
        - ``start`` (optional): ``noise = 1e-3``, ``seed = 0``.
        - ``solver`` (optional): ``backend`` (``"cholmod"`` / ``"scipy"``), ``gtol = 1e-10``,
          ``maxiter = 1000``; other keys are ignored.

    Returns
    -------
    dict
        JSON-able: ``K_strain``, ``K_pressure`` (null for a route not run), ``area_per_cell``,
        ``ground_energy``, ``fit_residual``, ``converged``, ``n_nodes``, ``n_springs``,
        ``cells``, ``route``, ``max_strain`` (asked for), ``max_strain_used`` (of the fits
        reported, after any halving), ``strain_ranges`` (``[max_strain, fit_residual]`` of
        every range tried), ``tension_only``, ``box`` (2 x 3 list, the ground-state lattice
        vectors), ``area`` (of the whole box), ``K_strain_linear``, ``K_pressure_linear``
        (the Hessian's linear response at the ground state, see :func:`elastic_constants`).

    Examples
    --------
    >>> out = run_bulk_modulus_scene({"lattice": {"type": "equilateral", "periodic": True},
    ...                               "protocol": {"type": "bulk-modulus", "route": "strain",
    ...                                            "n_points": 4}})
    >>> round(out["K_strain"], 4), out["K_pressure"], out["n_nodes"], out["max_strain_used"]
    (0.866, None, 1, 0.003)
    """
    lat = scene.get("lattice", {})
    if not lat.get("periodic", False):
        raise ValueError("[lattice] periodic: the bulk-modulus protocol needs periodic = true")
    energy = scene.get("energy", {})
    if energy.get("edge_springs", 0.0):
        raise ValueError("[energy] edge_springs: a periodic cell has no edges")
    proto = scene.get("protocol", {})
    start = scene.get("start", {})
    solver = scene.get("solver", {})
    bending = energy.get("bending", "none")
    opts = {}
    if bending not in (None, "none"):
        opts = {"bending": bending, "C": energy.get("C"), "k_theta": energy.get("k_theta")}
    cell = _scene_cell(lat, energy.get("k", 1.0))
    route = proto.get("route", "both")
    max_strain = proto.get("max_strain", 3e-3)
    tension_only = proto.get("tension_only", True)
    r = bulk_modulus(cell, route=route, max_strain=max_strain,
                     n_points=proto.get("n_points", 7),
                     tension_only=tension_only, noise=start.get("noise", 1e-3),
                     seed=start.get("seed", 0), backend=solver.get("backend"),
                     gtol=solver.get("gtol", 1e-10), maxiter=solver.get("maxiter", 1000), **opts)
    keys = ("K_strain", "K_pressure", "area_per_cell", "ground_energy", "fit_residual",
            "converged", "n_nodes", "n_springs", "cells", "area", "K_strain_linear",
            "K_pressure_linear")
    out = {key: r[key] for key in keys}
    out.update(route=route, max_strain=float(max_strain),
               max_strain_used=float(r["max_strain_used"]), strain_ranges=r["strain_ranges"],
               tension_only=bool(tension_only), box=r["box"].tolist())
    return out
