"""The energy model of a lattice: bars, optional hinges and extra terms, assembled sparse."""

from __future__ import annotations

import warnings

import numpy as np

from springfem.energy.assembly import Assembler, Term
from springfem.energy.contact import contact_kernel
from springfem.energy.terms import sheet_terms

__all__ = ["Model", "BENDING", "force_unit"]

#: Accepted values of ``bending``.
BENDING = (None, "none", "paper", "dihedral")


class Model:
    """Energy of a lattice as a sum of terms over one topology.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
        The sheet: its springs (rest lengths, stiffnesses) become bar elements.
    bending : {None, "none", "paper", "dihedral"}
        Hinge energy over every pair of triangles sharing an edge. ``"paper"``:
        ``C / (offset + n1 . n2)`` (the reference study's form); ``"dihedral"``:
        ``1/2 k_theta (theta - theta0)^2``. None or ``"none"``: no hinges are built.
    C : float or array_like of shape (H,), optional
        Paper-hinge constant in units of k a^2, one for all hinges or one per hinge (in the
        order of ``lattice.hinges()``, e.g. weakened on fold lines). Default ``k a^2 / 3000``
        (:mod:`springfem.energy.terms`) with ``k`` the mean stiffness of the mesh-edge springs and
        ``a`` the lattice spacing.
    k_theta : float or array_like of shape (H,), optional
        Dihedral-hinge stiffness (units of k a^2 per rad^2). Default 1e-3 k a^2.
    theta0 : float or array_like of shape (H,), optional
        Dihedral rest angles (rad). Default: the angles of ``lattice.points``.
    offset : float
        The 1.1 of the paper hinge.
    terms : sequence of springfem.energy.assembly.Term
        Extra terms (external potentials, point forces; see :mod:`springfem.energy.potentials`).
    contact : springfem.energy.contact.Contact, optional
        Repulsion between non-bonded nodes closer than its range (:mod:`springfem.energy.contact`).
        Its pairs are searched at every evaluation; when a new pair comes into range the
        assembly pattern is rebuilt with the union of all pairs found so far (``assembler``
        is then a new object, and ``pattern_version`` grows by one).

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(4, 4)
    >>> model = springfem.Model(lat, bending="paper")
    >>> round(model.energy(lat.points), 12) == round(model.n_hinges * model.C / 2.1, 12)
    True
    """

    def __init__(self, lattice, bending=None, *, C=None, k_theta=None, theta0=None,
                 offset=1.1, terms=(), contact=None):
        if bending not in BENDING:
            raise ValueError(f"bending must be one of {BENDING[1:]}, got {bending!r}")
        self.lattice = lattice
        self.bending = None if bending == "none" else bending
        self.n_nodes = lattice.n_nodes
        mesh_k = lattice.stiffness[lattice.spring_kind == 0]
        k_ref = float(np.mean(mesh_k)) if len(mesh_k) else 1.0
        built, hinge = sheet_terms(
            lattice.springs, lattice.stiffness, lattice.rest_length, bending=self.bending,
            hinge_nodes=lattice.hinges() if self.bending is not None else None,
            points=lattice.points, k_ref=k_ref, a=lattice.a, C=C, k_theta=k_theta,
            theta0=theta0, offset=offset)
        self.C, self.k_theta, self.theta0 = hinge["C"], hinge["k_theta"], hinge["theta0"]
        self.offset = offset
        self.extra_terms = list(terms)
        self.terms = built + self.extra_terms
        self.contact = contact
        self._contact_keys = np.zeros(0, dtype=np.int64)
        self.pattern_version = 0
        self.assembler = Assembler(self.n_nodes, self.terms)

    @property
    def n_hinges(self):
        """Number of hinge elements (0 without bending)."""
        return sum(t.n_elem for t in self.terms if "hinges" in t.name)

    def with_terms(self, terms):
        """The same lattice and hinges with extra ``terms`` (e.g. a squeeze) added."""
        return Model(self.lattice, self.bending, C=self.C, k_theta=self.k_theta,
                     theta0=self.theta0, offset=self.offset,
                     terms=self.extra_terms + list(terms), contact=self.contact)

    def with_contact(self, contact):
        """The same model with ``contact`` (a :class:`springfem.energy.contact.Contact` or None)."""
        return Model(self.lattice, self.bending, C=self.C, k_theta=self.k_theta,
                     theta0=self.theta0, offset=self.offset, terms=self.extra_terms,
                     contact=contact)

    def _update_contact(self, x):
        """Grow the contact term by the pairs in range at ``x`` that it does not hold yet."""
        found = self.contact.keys(self.contact.pairs(x))
        new = np.setdiff1d(found, self._contact_keys, assume_unique=True)
        if not len(new):
            return
        self._contact_keys = np.union1d(self._contact_keys, new)
        N = self.n_nodes
        pairs = np.column_stack([self._contact_keys // N, self._contact_keys % N])
        term = Term("contact", pairs, contact_kernel, (self.contact.k_c,),
                    {"r_c": self.contact.r_c})
        self.assembler = Assembler(N, self.terms + [term])
        self.pattern_version += 1

    def _x(self, x):
        x = np.asarray(x)
        if x.size != 3 * self.n_nodes:
            raise ValueError(f"positions must have shape ({self.n_nodes}, 3) or "
                             f"({3 * self.n_nodes},), got {x.shape}")
        if x.dtype.kind == "f" and x.dtype.itemsize < 8:
            warnings.warn(f"positions of dtype {x.dtype} are upcast to float64: their "
                          "rounding (relative 1e-7 for float32) limits how close the start is "
                          "to the one meant", RuntimeWarning, stacklevel=3)
        x = x.astype(float, copy=False).reshape(self.n_nodes, 3)
        if not np.all(np.isfinite(x)):
            bad = np.flatnonzero(~np.all(np.isfinite(x), axis=1))
            raise ValueError(f"non-finite positions at nodes {bad[:10].tolist()}")
        return x

    def evaluate(self, x, order=2, psd=False):
        """Energy, gradient (3N,) and Hessian (CSR, 3N x 3N) up to ``order`` (0, 1 or 2);
        with ``psd``, the sum of the element Hessians projected onto the positive
        semidefinite cone in place of the Hessian (:meth:`projected_hessian`)."""
        x = self._x(x)
        if self.contact is not None:
            self._update_contact(x)
        return self.assembler.evaluate(x, order, psd=psd)

    def energy(self, x):
        """Total energy at positions ``x`` (N, 3) or (3N,), in units of k a^2."""
        return self.evaluate(x, 0)[0]

    def gradient(self, x):
        """Gradient of the energy, shape (3N,), in units of k a."""
        return self.evaluate(x, 1)[1]

    def hessian(self, x):
        """Hessian (tangent stiffness), ``scipy.sparse.csr_matrix`` of shape (3N, 3N)."""
        return self.evaluate(x, 2)[2]

    def projected_hessian(self, x, which="all"):
        """Sum of the element Hessians, each projected onto the positive semidefinite cone.

        On the Hessian's pattern, equal to the Hessian where every element's is semidefinite
        (e.g. a sheet of stretched bars without hinges); a compressed bar keeps its axial
        stiffness and loses its negative transverse one, a hinge its negative curvatures
        (:mod:`springfem.elements.projection`). Units of k.

        Parameters
        ----------
        x : array_like, shape (N, 3) or (3N,)
        which : {"all", "bars"}
            ``"all"``: every element projected (hinges by a 12 x 12 eigendecomposition
            each), a positive semidefinite sum. ``"bars"``: only the bars (in closed form),
            every other term's Hessian as it is, so the sum may keep the hinges' (small)
            negative curvatures.

        Returns
        -------
        scipy.sparse.csr_matrix, shape (3N, 3N)
        """
        if which not in ("all", "bars"):
            raise ValueError(f"which must be 'all' or 'bars', got {which!r}")
        return self.evaluate(x, 2, psd=True if which == "all" else "closed-form")[2]

    def __repr__(self):
        names = ", ".join(f"{t.name} ({t.n_elem})" for t in self.terms)
        return f"Model({self.n_nodes} nodes: {names})"


def force_unit(model):
    """The force unit ``k a`` of a model (energy / length), which ``gtol`` is measured in.

    ``k`` is the mean spring stiffness and ``a`` the lattice spacing; 1 for a lattice
    without springs.

    Examples
    --------
    >>> from springfem import Model, lattices
    >>> force_unit(Model(lattices.equilateral(3, 3, a=2.0, k=5.0)))
    10.0
    """
    k = model.lattice.stiffness
    if not len(k):
        return 1.0
    return float(np.mean(k)) * float(model.lattice.a)
