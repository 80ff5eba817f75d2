"""The energy of a periodic cell over its unknowns, its relaxation and linear response.

The cells and their builders are in :mod:`springfem.lattices.cells` (re-exported here); the bulk
modulus protocol is :mod:`springfem.protocols.bulk_modulus`.

:class:`PeriodicProblem` treats every distinct (node, shift) pair of the elements as a
*virtual node*. The ordinary :class:`~springfem.energy.assembly.Assembler` assembles E, g_v and H_v
over the virtual nodes; a constant sparse Jacobian ``J`` maps the cell unknowns ``u`` (free
node coordinates, then the box unknowns) to the virtual positions, which are linear in ``u``,
so ``g = J^T g_v`` and ``H = J^T H_v J`` exactly (no curvature term). ``H`` lives on a pattern
built once; each evaluation maps ``H_v.data`` to ``H.data`` with one sparse product. Its bars
and hinges are built by :func:`springfem.energy.terms.sheet_terms`, as those of
:class:`springfem.Model`.

Unknowns. Node ``pin`` (default 0) is held, which removes the three translations. With
``box="free"`` three box unknowns ``w`` follow the node coordinates:
``L1 = L1_0 + w0 e1``, ``L2 = L2_0 + w1 e1 + w2 e2`` with ``e1 = L1_0 / |L1_0|`` and
``e2 = z x e1``: every in-plane deformation of the box except its rotation (which, with the
translations, is a zero mode), the box staying in the plane.

Pressure. ``E + P A`` with ``A = (L1 x L2) . z`` the area of the cell: its gradient and
Hessian with respect to ``w`` enter the problem (A is bilinear in ``w``).

:func:`relax_cell` relaxes a cell (:func:`springfem.relax` on its problem),
:func:`find_ground_state` finds its zero-stress state, :func:`elastic_constants` gives the
moduli in linear response from the Hessian.

Examples
--------
>>> cell = equilateral_cell((2, 2))
>>> res = relax_cell(cell, box="free")
>>> bool(res.converged), res.energy < 1e-20
(True, True)
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from springfem.energy.assembly import Assembler
from springfem.energy.terms import sheet_terms
from springfem.lattices.cells import (
    PeriodicCell,
    as_box,
    box_area,
    equilateral_cell,
    puckered_cell,
    puckered_symmetric_cell,
)
from springfem.solvers import linalg
from springfem.solvers.relaxation import relax

__all__ = [
    "PeriodicCell",
    "PeriodicProblem",
    "equilateral_cell",
    "puckered_cell",
    "puckered_symmetric_cell",
    "relax_cell",
    "ground_start",
    "find_ground_state",
    "elastic_constants",
    "apex_heights",
    "PeriodicWarning",
    "BOX_MODES",
]

#: Values of ``box`` in :class:`PeriodicProblem` and :func:`relax_cell`.
BOX_MODES = ("fixed", "free")


class PeriodicWarning(UserWarning):
    """A periodic measurement ran but its result is suspicious (e.g. a non-quadratic fit)."""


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
    """A periodic cell's energy over its unknowns: what :func:`springfem.solvers.newton.newton`
    minimises.

    Same protocol as :class:`springfem.energy.problem.Problem`: ``n``, ``scale``,
    ``evaluate(u, order) -> (E, g, H)`` and ``full(u)`` (node positions), plus
    ``force_unit``: :func:`springfem.relax` takes it as a prebuilt problem
    (:func:`springfem.solvers.relaxation.is_problem`). Also :meth:`box` and :meth:`area`.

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
        and ``offset`` (defaults ``k a^2 / 3000``, ``1e-3 k a^2`` of
        :mod:`springfem.energy.terms` with ``k`` the mean spring stiffness, the angles at ``x0``,
        1.1).

    Attributes
    ----------
    n : int
        Number of unknowns: ``3 N - 3`` (pinned) plus 3 for a free box.
    n_virtual : int
        Number of virtual nodes (distinct node images used by the elements).
    J : scipy.sparse.csr_matrix, shape (3 n_virtual, n)
        The constant map from unknowns to virtual positions.
    force_unit : float
        ``k a`` (mean spring stiffness times spacing), the unit of a relative ``gtol`` in
        :func:`springfem.relax`.
    C, k_theta, theta0
        The hinge parameters used (None where not used).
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
        self.box_base = as_box(cell.box if box0 is None else box0)
        if box_area(self.box_base) <= 0:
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
        self.force_unit = (float(np.mean(cell.stiffness)) if cell.n_springs else 1.0) * cell.a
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
        self.bending = bending
        k_ref = float(np.mean(cell.stiffness)) if cell.n_springs else 1.0
        terms, hinge = sheet_terms(
            vs[0], cell.stiffness, cell.rest_length, bending=bending,
            hinge_nodes=vs[1] if bending is not None else None,
            points=self._virtual_positions(self.x_base, self.box_base), k_ref=k_ref,
            a=cell.a, C=C, k_theta=k_theta, theta0=theta0, offset=offset)
        self.C, self.k_theta, self.theta0 = hinge["C"], hinge["k_theta"], hinge["theta0"]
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
        return box_area(self.box(u))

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
        E += P * box_area(L)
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
# relaxation and linear response
# --------------------------------------------------------------------------------------


def relax_cell(cell, box="fixed", *, x0=None, box0=None, pressure=0.0, pin=0, backend=None,
               gtol=1e-10, maxiter=1000, problem=None, **problem_options):
    """Relax a periodic cell with trust-region Newton: :func:`springfem.relax` on its problem.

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
        Newton's stopping rule and iteration limit. ``gtol`` is the absolute gradient
        max-norm (energy / length: units of k a only when k a = 1, as in the builders'
        defaults).
    problem : PeriodicProblem, optional
        Reuse this problem (its base state is replaced by ``x0``, ``box0``): saves the
        pattern build when relaxing the same cell many times.
    **problem_options
        ``bending``, ``C``, ``k_theta``, ``theta0``, ``offset`` of :class:`PeriodicProblem`.

    Returns
    -------
    springfem.solvers.result.RelaxResult
        As :func:`springfem.relax` (``x`` the positions (N, 3), ``energy`` = E + P A), plus
        ``box`` (2, 3), ``area``, ``pressure``, ``spring_energy`` (E without P A) and
        ``problem``.
    """
    backend = linalg.direct_backend(backend)
    if problem is not None and problem.box_mode != box:
        raise ValueError(f"problem has box={problem.box_mode!r}, not {box!r}")
    if problem is None:
        problem = PeriodicProblem(cell, x0, box0, box=box, pressure=pressure, pin=pin,
                                  **problem_options)
    else:
        problem.x_base = np.array(cell.nodes if x0 is None else x0, dtype=float).reshape(-1, 3)
        problem.box_base = as_box(cell.box if box0 is None else box0)
        problem.pressure = float(pressure)
    # The bulk modulus is the response of the flat cell (docs/model.md): under
    # compression that branch is a saddle against buckling, and it is the one wanted.
    res = relax(problem, method="newton", backend=backend, subproblem="exact", gtol_abs=gtol,
                maxiter=maxiter, escape_saddles=False)
    L = problem.box(res.u)
    A = box_area(L)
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
    route of :func:`springfem.protocols.bulk_modulus.bulk_modulus` measures) and
    ``K_pressure = 1 / (S11 + S22 + 2 S12)``, ``S = C^-1`` (the box shape free, what the
    pressure route measures). They agree when the cell is elastically isotropic (any 3-fold
    symmetric lattice).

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
    springfem.solvers.linalg.NotPositiveDefinite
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
    A0 = box_area(L)
    C = Ti.T @ S @ Ti / A0
    compliance = np.linalg.inv(C)
    return {"C": C, "K_strain": float((C[0, 0] + C[1, 1] + 2 * C[0, 1]) / 4),
            "K_pressure": float(1 / compliance[:2, :2].sum()), "area": A0}


# --------------------------------------------------------------------------------------
# measurements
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
