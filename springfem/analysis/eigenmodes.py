"""The k lowest vibration modes of a state: eigenvalues, mode shapes, rigid and floppy counts.

:func:`eigenmodes` solves ``H v = lambda M v`` for the Hessian H at a state (free, or reduced
by constraints) and a diagonal node mass matrix M (the identity without masses), with the
rigid motions that the constraints allow and that cost no energy either projected out
(``rigid="remove"``) or kept (``rigid="include"``). It reports

- the eigenvalues (units of k, energy per length squared; with masses k / m) and, with
  masses, the angular frequencies ``omega = sqrt(lambda)`` (units of sqrt(k / m));
- the mode shapes as (k, N, 3) on every node (constrained coordinates zero), orthonormal
  (M-orthonormal with masses);
- ``n_rigid`` (rigid zero modes), ``n_floppy`` (further eigenvalues with ``|lambda| <=
  threshold = rel_tol * lambda_max``), ``gap`` (the first eigenvalue above the threshold)
  and the residuals ``||H v - lambda M v|| / ||H||``.

:func:`node_masses` builds uniform or area-lumped masses. The eigen-solvers are those of
:mod:`springfem.solvers.modal`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from springfem.energy.problem import Problem
from springfem.progress import stage
from springfem.solvers.linalg import rigid_modes
from springfem.solvers.modal import MODAL_METHODS, deflated_lowest
from springfem.solvers.spectrum import largest_eigenvalue

__all__ = ["ModesResult", "eigenmodes", "node_masses", "MASSES", "RIGID"]

#: Node masses :func:`node_masses` builds (``None``: no masses, ``H v = lambda v``).
MASSES = ("uniform", "area")

#: ``rigid`` of :func:`eigenmodes`: project the rigid zero modes out, or keep them.
RIGID = ("remove", "include")

#: A rigid motion is allowed by the constraints when its constrained components have a
#: norm below this (it is 0 or O(1)).
_ALLOWED = 1e-8


@dataclass
class ModesResult:
    """The k lowest modes of a state (plain data).

    Attributes
    ----------
    eigenvalues : ndarray, shape (k,)
        Ascending. Units of k (energy / length^2) without masses, k / m with masses.
    frequencies : ndarray, shape (k,), or None
        With masses: angular frequencies ``sqrt(max(lambda, 0))`` in units of sqrt(k / m)
        (radians per unit time); None without masses.
    modes : ndarray, shape (k, N, 3)
        Mode j on every node; zero on fixed and prescribed nodes, and along the directions
        line and plane constraints forbid. Orthonormal (``sum(modes[i] * modes[j]) = delta_ij``);
        with masses M-orthonormal (``sum(m[:, None] * modes[i] * modes[j]) = delta_ij``).
        Signs are arbitrary, and so is the basis within a repeated eigenvalue.
    n_rigid : int
        Rigid zero modes: rigid motions (3 translations, 3 rotations) the constraints allow
        (6 for a free sheet, 3 with one node fixed, 1 with two, 0 with three non-collinear
        ones) and, when the model has external potentials (``Model(terms=...)``), whose
        energy is within the threshold (a load can pin some of them).
        With ``rigid="remove"`` they are projected out of the problem; with ``"include"``
        they are among the k modes (the first ones).
    n_floppy : int
        Eigenvalues with ``|lambda| <= threshold`` other than the rigid ones, among the k
        computed (a lower bound when ``gap`` is None).
    n_negative : int
        Eigenvalues ``< -threshold`` (0 at a minimum).
    gap : float or None
        The first eigenvalue above the threshold (units of ``eigenvalues``); None when every
        computed eigenvalue is within it (ask for a larger k).
    threshold : float
        ``rel_tol * lambda_max``.
    lambda_max : float
        Largest eigenvalue of the problem (of ``(H, M)`` with masses).
    residuals : ndarray, shape (k,)
        ``||H v - lambda M v|| / ||H||`` of every mode in the mass-scaled reduced problem
        (``||M^-1/2 H M^-1/2 u - lambda u||`` over that matrix's norm, u of unit norm),
        ``||H||`` its largest eigenvalue magnitude.
    rigid : str
        ``"remove"`` or ``"include"``.
    masses : ndarray, shape (N,), or None
        Node masses used (units of m).
    method, backend : str
        How the eigenpairs were computed (:class:`springfem.solvers.modal.ModalSolve`).
    sigma : float or None
        The shift of shift-invert.
    n_unknowns : int
        Size of the (reduced) problem.
    rigid_energy : float
        Largest ``|v^T H v| / lambda_max`` over the unit rigid motions the constraints allow
        (mass-scaled): about round-off at a minimum without loads; larger away from a
        minimum, where the rotations are not exact zero modes of H.
    iterations : int
        LOBPCG iterations (0 for the other methods).
    """

    eigenvalues: np.ndarray
    frequencies: np.ndarray | None
    modes: np.ndarray
    n_rigid: int
    n_floppy: int
    n_negative: int
    gap: float | None
    threshold: float
    lambda_max: float
    residuals: np.ndarray
    rigid: str
    masses: np.ndarray | None
    method: str
    backend: str | None
    sigma: float | None
    n_unknowns: int
    rigid_energy: float = 0.0
    iterations: int = 0

    def __repr__(self):
        gap = "none" if self.gap is None else f"{self.gap:.3g}"
        unit = "k / m" if self.masses is not None else "k"
        low = f"{self.eigenvalues[0]:.3g}" if self.k else "-"
        return (f"ModesResult({self.k} modes from {low} {unit}; {self.n_rigid} rigid "
                f"({self.rigid}), {self.n_floppy} floppy, gap {gap}; modes {self.modes.shape}; "
                f"{self.method}" + (f"/{self.backend})" if self.backend else ")"))

    @property
    def k(self):
        """Number of modes."""
        return len(self.eigenvalues)

    def summary(self):
        """JSON-able numbers (no mode shapes): counts, gap, threshold, method, residuals."""
        return {"k": self.k, "n_rigid": self.n_rigid, "n_floppy": self.n_floppy,
                "n_negative": self.n_negative, "gap": self.gap, "threshold": self.threshold,
                "lambda_max": self.lambda_max, "rigid": self.rigid,
                "masses": self.masses is not None, "method": self.method,
                "backend": self.backend, "sigma": self.sigma, "n_unknowns": self.n_unknowns,
                "iterations": self.iterations, "rigid_energy": self.rigid_energy,
                "max_residual": float(np.max(self.residuals)) if self.k else 0.0,
                "eigenvalue_unit": "k / m" if self.masses is not None else "k",
                "frequency_unit": "sqrt(k / m)" if self.masses is not None else None}


def node_masses(lattice, kind="uniform", density=1.0):
    """Node masses of a lattice: uniform, or lumped from the triangle areas.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
    kind : {"uniform", "area"}
        ``"uniform"``: every node ``density``; ``"area"``: node i gets ``density`` times a
        third of the area of each triangle it belongs to, at the reference positions
        ``lattice.points`` (the masses sum to ``density`` times the sheet's area).
    density : float
        Mass per node (uniform) or per unit area (area), > 0.

    Returns
    -------
    ndarray, shape (N,)
        Units of m.

    Raises
    ------
    ValueError
        For an unknown kind or a density that is not > 0.

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(2, 2)   # two unit triangles, area sqrt(3)/4 each
    >>> np.round(node_masses(lat, "area") * 12 / np.sqrt(3), 12).tolist()
    [1.0, 2.0, 2.0, 1.0]
    """
    if kind not in MASSES:
        raise ValueError(f"masses must be one of {MASSES}, got {kind!r}")
    if not (np.isfinite(density) and density > 0):
        raise ValueError(f"density must be a number > 0, got {density!r}")
    N = lattice.n_nodes
    if kind == "uniform":
        return np.full(N, float(density))
    x, t = np.asarray(lattice.points, dtype=float), np.asarray(lattice.triangles)
    area = 0.5 * np.linalg.norm(np.cross(x[t[:, 1]] - x[t[:, 0]], x[t[:, 2]] - x[t[:, 0]]),
                                axis=1)
    m = np.zeros(N)
    np.add.at(m, t.ravel(), np.repeat(area / 3.0, 3))
    return density * m  # > 0: every node of a lattice is in a triangle of non-zero area


def _masses(lattice, masses, density):
    """(N,) masses or None, from None, a kind name or an array."""
    if masses is None:
        return None
    if isinstance(masses, str):
        return node_masses(lattice, masses, density)
    m = np.asarray(masses, dtype=float).ravel()
    if m.shape != (lattice.n_nodes,) or not np.all(np.isfinite(m)) or np.any(m <= 0):
        raise ValueError(f"masses must be None, one of {MASSES} or {lattice.n_nodes} numbers "
                         "> 0")
    return m


def _allowed_rigid(x, T):
    """Orthonormal rigid motions (3N, r) that the constraints allow: ``T T^T v = v``."""
    R = rigid_modes(x)
    leak = R - T @ (T.T @ R)
    _, s, Wt = np.linalg.svd(leak, full_matrices=False)  # 3N >= 6 rows: Wt is (r, r)
    return R @ Wt[s <= _ALLOWED].T


def _rigid_zero(Hs, Rs, threshold, invariant):
    """The rigid zero modes in span(Rs) (orthonormal, scaled space): (basis (n, r), mu).

    ``mu`` are the eigenvalues of ``Rs^T Hs Rs``, the Hessian's energies along the allowed
    rigid motions. Without external potentials (``invariant``) the energy does not change
    under a rigid motion, so all of span(Rs) is rigid, whatever ``mu`` (which is ``O(|g|)``
    away from a minimum, or with residual stress after a loose relaxation); a load can
    make some of them stiff, and then only the part within the threshold is rigid.
    """
    if Rs.shape[1] == 0:
        return Rs, np.zeros(0)
    mu, Y = np.linalg.eigh(Rs.T @ (Hs @ Rs))
    if invariant:
        return Rs, mu
    keep = np.abs(mu) <= threshold
    return Rs @ Y[:, keep], mu


def _counts(w, threshold, n_rigid, rigid):
    """(n_negative, n_floppy, gap) of ascending eigenvalues w."""
    n_neg = int(np.sum(w < -threshold))
    zero = int(np.sum(np.abs(w) <= threshold))
    above = w[w > threshold]
    n_floppy = zero - (n_rigid if rigid == "include" else 0)
    return n_neg, max(n_floppy, 0), float(above[0]) if len(above) else None


def eigenmodes(model, x, k=20, *, constraints=None, rigid="remove", masses=None, density=1.0,
               method="auto", sigma=None, rel_tol=1e-8, backend=None, tol=None, maxiter=None,
               preconditioner="amg", progress=None):
    """The k lowest modes of the state x: eigenvalues, shapes, rigid and floppy counts, gap.

    Parameters
    ----------
    model : springfem.Model
        Its Hessian at x (every term: bars, hinges, loads) is the stiffness.
    x : array_like, shape (N, 3) or (3N,)
        The state, usually a relaxed one (prescribed nodes are taken at their prescribed
        positions).
    k : int
        Number of modes (after the rigid ones are removed, with ``rigid="remove"``).
    constraints : springfem.Constraints, optional
        Fixed, line, plane and prescribed nodes: the modes are those of the reduced problem
        ``T^T H T`` (:class:`springfem.energy.problem.Problem`), written back on all nodes.
    rigid : {"remove", "include"}
        ``"remove"``: project the rigid zero modes out (an explicit projector, not a count
        of eigenvalues to skip: see :func:`springfem.solvers.modal.deflated_lowest`);
        ``"include"``: keep them among the k modes.
    masses : {None, "uniform", "area"} or array_like (N,)
        Node masses for ``H v = lambda M v`` (:func:`node_masses`); None solves
        ``H v = lambda v``.
    density : float
        With ``masses="uniform"`` or ``"area"``: mass per node or per unit area.
    method : {"auto", "shift-invert", "lobpcg", "dense"}
        The eigen-solver (:func:`springfem.solvers.modal.deflated_lowest`): ``"auto"`` takes
        shift-invert on a CHOLMOD factor (scipy without CHOLMOD), LOBPCG with an AMG
        preconditioner above 3e6 unknowns, dense for tiny problems.
    sigma : float, optional
        Shift-invert shift (units of ``eigenvalues``); default just below the spectrum. A
        sigma inside the spectrum gives the k modes nearest it.
    rel_tol : float
        ``threshold = rel_tol * lambda_max``: the eigenvalues of magnitude below it are zero
        modes (rigid or floppy).
    backend : {"cholmod", "scipy"}, optional
        Factorisation of shift-invert.
    tol, maxiter : optional
        LOBPCG's residual tolerance and iteration cap.
    preconditioner : {"amg", "none"} or LinearOperator
        LOBPCG's preconditioner: AMG (pyamg), none, or an approximate inverse of the
        (reduced, mass-scaled) Hessian, such as the factor of an earlier Hessian.
    progress : None, bool or file-like
        Show the stage ``modes`` with its four phases (Hessian, largest eigenvalue, rigid
        motions, the k lowest eigenpairs) as each starts (:mod:`springfem.progress`).
        None (default): as the code around it (off unless turned on); True: on
        ``sys.stderr``; a stream: there.

    Returns
    -------
    ModesResult

    Examples
    --------
    A free flat equilateral sheet of springs: its 16 out-of-plane displacements and 3
    in-plane rigid motions are zero modes, 6 of them rigid.

    >>> import springfem
    >>> lat = springfem.lattices.equilateral(4, 4)
    >>> r = eigenmodes(springfem.Model(lat), lat.points, k=15)
    >>> r.n_rigid, r.n_floppy, r.modes.shape, r.gap > 0.1
    (6, 13, (15, 16, 3), True)
    """
    if rigid not in RIGID:
        raise ValueError(f"rigid must be one of {RIGID}, got {rigid!r}")
    if method not in MODAL_METHODS:
        raise ValueError(f"method must be one of {MODAL_METHODS}, got {method!r}")
    if not (np.isfinite(rel_tol) and 0 < rel_tol < 1):
        raise ValueError(f"rel_tol must lie in (0, 1), got {rel_tol!r}")
    if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1:
        raise ValueError(f"k must be an integer >= 1, got {k!r}")
    with stage("modes", total=4, progress=progress, unit="phase") as shown:
        shown.phase(f"Hessian of {model.lattice.n_nodes} nodes")
        problem = Problem(model, x, constraints)
        T = problem.basis()
        H = problem.evaluate(np.zeros(problem.n), 2)[2]
        m = _masses(model.lattice, masses, density)
        d = np.ones(problem.n) if m is None else 1.0 / np.sqrt(T.T @ np.repeat(m, 3))
        Hs = (sp.diags(d) @ H @ sp.diags(d)).tocsr()  # M^-1/2 H M^-1/2, M diagonal
        shown.update()
        shown.phase("largest eigenvalue")
        lam_max = largest_eigenvalue(Hs)
        threshold = rel_tol * max(lam_max, 0.0)
        shown.update()
        shown.phase("rigid motions")
        # M^1/2 T^T R: the rigid motions, scaled
        Rs = (T.T @ _allowed_rigid(problem.x_base, T)) / d[:, None]
        Rs = np.linalg.qr(Rs)[0] if Rs.shape[1] else Rs
        Rz, mu = _rigid_zero(Hs, Rs, threshold, invariant=not model.extra_terms)
        n_rigid = Rz.shape[1]
        deflate = Rz if rigid == "remove" else None
        shown.update()
        shown.phase(f"{int(k)} lowest eigenpairs of {problem.n} unknowns")
        solved = deflated_lowest(Hs, int(k), deflate, method=method, sigma=sigma,
                                 backend=backend, tol=tol, maxiter=maxiter,
                                 preconditioner=preconditioner)
        shown.update()
    w, U = solved.eigenvalues, solved.vectors
    norm = max(lam_max, -float(w[0]) if len(w) else 0.0, np.finfo(float).tiny)
    residuals = np.linalg.norm(Hs @ U - U * w, axis=0) / norm
    modes = (T @ (U * d[:, None])).T.reshape(len(w), -1, 3)
    n_neg, n_floppy, gap = _counts(w, threshold, n_rigid, rigid)
    return ModesResult(eigenvalues=w, frequencies=None if m is None else np.sqrt(np.maximum(w, 0)),
                       modes=modes, n_rigid=n_rigid, n_floppy=n_floppy, n_negative=n_neg,
                       gap=gap, threshold=float(threshold), lambda_max=float(lam_max),
                       residuals=residuals, rigid=rigid, masses=m, method=solved.method,
                       backend=solved.backend, sigma=solved.sigma, n_unknowns=problem.n,
                       iterations=solved.iterations,
                       rigid_energy=float(np.max(np.abs(mu)) / norm) if len(mu) else 0.0)
