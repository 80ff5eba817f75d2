"""AMG-preconditioned Krylov solvers for Hessians too large to factorise.

Two objects plug into the drivers the way the sparse Cholesky does:

- :class:`KrylovFactor` has the interface of :class:`springfem.solvers.linalg.CholmodFactor`:
  ``factor(A, shift)`` builds a smoothed-aggregation AMG hierarchy (pyamg) on ``A + shift I``
  and ``solve(b)`` runs preconditioned conjugate gradients, raising
  :class:`~springfem.solvers.linalg.NotPositiveDefinite` when the matrix shows non-positive
  curvature (how the implicit flow learns that its step must shrink).
- :class:`~springfem.solvers.steihaug.SteihaugSubproblem` (:mod:`springfem.solvers.steihaug`,
re-exported
  here) solves the trust-region subproblem of :func:`springfem.solvers.newton.newton` by
  Steihaug-Toint truncated CG, preconditioned by this hierarchy, built on ``H + sigma I``
  with ``sigma >= 0`` large enough for a positive definite preconditioner.

Choices, measured on clamped paper-bending sheets (``springfem bench krylov``):

- Near-null space ``B``: the three translations per 3 x 3 node block (pyamg's default for
  block size 3), or the six rigid-body modes of :func:`rigid_body_modes` when the node
  positions are given (``near_null=``). The rotations matter for thin sheets: the bending
  modes are z-displacements linear in x and y, and with them CG takes 2-3x fewer iterations
  (1e4 nodes: 253 -> 92, 1e5 nodes: 412 -> 220 to 1e-10). The Hessian alone does not carry
  the positions, so ``springfem.relax`` gets translations.
- Hierarchy reuse: when the sparsity pattern is unchanged and the 3 x 3 block diagonal of
  ``A + shift I`` has moved by less than ``reuse_tol`` (relative, Frobenius) since the last
  full setup, the aggregates and smoothed prolongators ``P`` are kept and only the Galerkin
  coarse matrices ``R A P``, the smoothers and the coarse solver are recomputed. That costs
  a quarter to a third of a full setup and gave the same CG iteration counts for geometry
  changes of 1% and shift changes of 100x; a full setup runs again when the change is
  larger or a CG solve took more than ``rebuild_ratio`` times the iterations measured right
  after the last full setup. ``nanalyze`` counts full setups, ``nfactor`` every call.
- Indefiniteness tests, each rigorous up to round-off: a non-positive-definite 3 x 3
  diagonal block or an indefinite Galerkin coarsest matrix ``P^T A P`` (in ``factor``), CG
  curvature ``d.A d <= 0`` or a non-positive preconditioned residual ``r.z <= 0`` (in
  ``solve``; the symmetric V-cycle of a positive definite matrix is positive definite).
  Unlike a Cholesky factorisation they are sufficient, not necessary: ``factor`` does not
  certify positive definiteness, an indefinite matrix may only be found out by ``solve``
  (callers must catch :class:`~springfem.solvers.linalg.NotPositiveDefinite` from both), and CG
  can even converge on an indefinite matrix whose negative modes ``b`` hardly excites.
- Steihaug: the preconditioner shift ``sigma``, the forcing term and the Cauchy-point
  safeguard are described in :class:`~springfem.solvers.steihaug.SteihaugSubproblem`.
- Seeds: pyamg's setup draws random vectors from numpy's legacy global RNG; it is seeded
  (and the caller's state restored) so the same matrix always gives the same hierarchy.
"""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import scipy.sparse as sp
from pyamg.aggregation import smoothed_aggregation_solver
from pyamg.relaxation.smoothing import change_smoothers

from springfem.solvers.linalg import (
    NotPositiveDefinite,
    block_diagonal,
    min_block_eigenvalue,
    node_blocksize,
    rigid_modes,
)
from springfem.solvers.steihaug import FORCING, SteihaugSubproblem

__all__ = ["KrylovFactor", "SteihaugSubproblem", "rigid_body_modes", "FORCING"]

#: Smoother used on every level (pyamg's default for smoothed aggregation): symmetric, so
#: the V-cycle is a symmetric preconditioner.
_SMOOTHER = ("block_gauss_seidel", {"sweep": "symmetric"})

#: Relative size below which a coarsest-level eigenvalue counts as round-off.
_COARSE_RTOL = 1e-10


def rigid_body_modes(points, dofs=None):
    """The rigid-body modes of :func:`springfem.solvers.linalg.rigid_modes`, restricted to ``dofs``.

    Parameters
    ----------
    points : array_like, shape (N, 3)
        Node positions.
    dofs : array_like of int, optional
        Coordinates ``3 i + c`` kept as unknowns (e.g. after fixing nodes). Default: all.

    Returns
    -------
    ndarray, shape (len(dofs), 6)
        Orthonormal columns: 3 translations, then the rotations about the principal axes
        through the centroid (fewer for collinear nodes).

    Examples
    --------
    >>> B = rigid_body_modes([[0, 0, 0], [1, 0, 0], [0, 1, 0]])
    >>> B.shape
    (9, 6)
    """
    B = rigid_modes(points)  # orthonormal; any basis of the same span serves AMG
    return B if dofs is None else B[np.asarray(dofs)]


@contextlib.contextmanager
def _seeded(seed=0):
    """Seed numpy's legacy global RNG (pyamg's spectral-radius estimates draw from it) and
    restore the caller's state afterwards: the same matrix gives the same hierarchy."""
    state = np.random.get_state()  # noqa: NPY002 - pyamg draws from the legacy RNG
    np.random.seed(seed)  # noqa: NPY002
    try:
        yield
    finally:
        np.random.set_state(state)  # noqa: NPY002


class _Hierarchy:
    """A pyamg smoothed-aggregation hierarchy with our own V-cycle and coarse solve."""

    def __init__(self, ml, presmoother=_SMOOTHER, postsmoother=_SMOOTHER):
        self.ml = ml
        self.smoothers = (presmoother, postsmoother)
        self.coarse_setup()

    @property
    def levels(self):
        return self.ml.levels

    def coarse_setup(self):
        """Eigen-decompose the coarsest matrix: pseudo-inverse and definiteness test."""
        Ac = self.levels[-1].A
        Ac = Ac.toarray() if sp.issparse(Ac) else np.asarray(Ac)
        w, V = np.linalg.eigh(0.5 * (Ac + Ac.T))
        top = float(np.max(np.abs(w), initial=0.0))
        self.coarse_min = float(w[0]) if len(w) else 0.0
        self.coarse_top = top
        keep = np.abs(w) > 1e3 * np.finfo(float).eps * max(len(w), 1) * top
        self._V = V[:, keep]
        self._winv = 1.0 / w[keep]

    def coarse_indefinite(self):
        return self.coarse_min < -_COARSE_RTOL * self.coarse_top

    def refresh(self, A):
        """New fine matrix, same prolongators: Galerkin products, smoothers, coarse solve."""
        levels = self.levels
        levels[0].A = A
        for lvl, nxt in zip(levels[:-1], levels[1:]):
            Ac = lvl.R @ lvl.A @ lvl.P
            Ac.symmetry = "symmetric"
            nxt.A = Ac
        with _seeded():
            change_smoothers(self.ml, *self.smoothers)
        self.coarse_setup()

    def coarse_solve(self, b):
        return self._V @ (self._winv * (self._V.T @ b))

    def vcycle(self, b, lvl=0):
        """One symmetric V-cycle for ``A_lvl x = b`` from x = 0."""
        levels = self.levels
        if lvl == len(levels) - 1:
            return self.coarse_solve(b)
        L = levels[lvl]
        x = np.zeros_like(b)
        L.presmoother(L.A, x, b)
        x += L.P @ self.vcycle(L.R @ (b - L.A @ x), lvl + 1)
        L.postsmoother(L.A, x, b)
        return x


class KrylovFactor:
    """AMG-preconditioned conjugate gradients behind the factor interface.

    ``factor(A, shift)`` prepares to solve ``(A + shift I) x = b``; ``solve(b)`` runs
    preconditioned CG to relative residual ``cg_tol``.

    Parameters
    ----------
    cg_tol : float
        Relative residual ``|b - (A + shift I) x| / |b|`` at which CG stops.
    cg_maxiter : int, optional
        CG iteration limit (default 2000). On reaching it ``solve`` returns the last iterate
        (the best in the energy norm of the error, which CG minimises) and sets
        ``last_converged = False``; it does not raise.
    near_null : array_like, shape (n, k), optional
        Near-null space ``B`` of the AMG (e.g. :func:`rigid_body_modes`). Default: the
        translations of the 3 x 3 node blocks (constants if ``n`` is not a multiple of 3).
    reuse_tol : float
        Largest relative change of the block diagonal of ``A + shift I`` since the last full
        AMG setup for which the prolongators are reused (0 disables reuse).
    rebuild_ratio : float
        A full setup is forced when a solve with a reused hierarchy takes more than this
        many times the CG iterations of the first solve after the last full setup.
    amg_options : dict, optional
        Extra keyword arguments of ``pyamg.smoothed_aggregation_solver`` (e.g.
        ``smooth="energy"``, ``max_coarse``).

    Attributes
    ----------
    nfactor, nanalyze : int
        ``factor`` calls, and full AMG setups among them.
    nsolve : int
        V-cycles applied (each CG iteration of ``solve`` applies one).
    last_cg_iterations : int
        CG iterations of the last ``solve``.
    last_converged : bool
        Whether the last ``solve`` reached ``cg_tol``.
    last_residual : float
        Its relative residual.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> A = sp.diags([-1.0, 2.5, -1.0], [-3, 0, 3], shape=(300, 300), format="csr")
    >>> f = KrylovFactor(cg_tol=1e-12)
    >>> f.factor(A, shift=0.1)
    >>> b = np.ones(300)
    >>> x = f.solve(b)
    >>> bool(np.linalg.norm(A @ x + 0.1 * x - b) <= 1e-10 * np.linalg.norm(b))
    True
    """

    name = "krylov"

    def __init__(self, cg_tol=1e-10, cg_maxiter=None, *, near_null=None, reuse_tol=0.25,
                 rebuild_ratio=1.5, amg_options=None):
        if not cg_tol > 0:
            raise ValueError(f"cg_tol must be positive, got {cg_tol!r}")
        self.cg_tol = float(cg_tol)
        self.cg_maxiter = 2000 if cg_maxiter is None else int(cg_maxiter)
        self.near_null = None if near_null is None else np.asarray(near_null, dtype=float)
        self.reuse_tol = float(reuse_tol)
        self.rebuild_ratio = float(rebuild_ratio)
        self.amg_options = dict(amg_options or {})
        self.nfactor = 0
        self.nanalyze = 0
        self.nsolve = 0
        self.shift = 0.0
        self.last_cg_iterations = 0
        self.last_converged = True
        self.last_residual = 0.0
        self.last_reused = False
        self._h = None  # _Hierarchy
        self._A = None  # A + shift I, BSR (or CSR for block size 1)
        self._pattern = None
        self._diag_ref = None  # block diagonal at the last full setup
        self._ref_iterations = None
        self._stale = False

    # -- setup ---------------------------------------------------------------------------

    def factor(self, A, shift=0.0):
        """Prepare to solve ``(A + shift I) x = b``.

        Raises
        ------
        NotPositiveDefinite
            A 3 x 3 diagonal block or the Galerkin coarsest matrix of ``A + shift I`` is not
            positive definite (so neither is ``A + shift I``), or the AMG setup broke down.
        """
        self.nfactor += 1
        self.shift = float(shift)
        M, D = self._shifted(A, self.shift)
        lam = min_block_eigenvalue(D)
        if not lam > 0:
            self._A = None
            raise NotPositiveDefinite(f"a diagonal block of A + shift I has eigenvalue {lam:.3e}")
        self._A = M
        if self._can_reuse(M, D):
            self._h.refresh(M)
            self.last_reused = True
        else:
            self._setup(M, D)
            self.last_reused = False
        if not np.isfinite(self._h.coarse_min) or self._h.coarse_indefinite():
            self._stale = True  # built on an indefinite matrix: never reuse it
            self._A = None
            raise NotPositiveDefinite("the Galerkin coarse matrix P^T (A + shift I) P has "
                                      f"eigenvalue {self._h.coarse_min:.3e}")

    def _shifted(self, A, shift):
        """``A + shift I`` in block form (BSR for 3 x 3 blocks) and its diagonal blocks."""
        A = sp.csr_matrix(A)
        n = A.shape[0]
        if A.shape != (n, n):
            raise ValueError(f"A must be square, got shape {A.shape}")
        bs = node_blocksize(n)
        D = block_diagonal(A, bs) + shift * np.eye(bs)
        M = A + shift * sp.identity(n, format="csr") if shift else A
        M = M.tobsr(blocksize=(bs, bs)) if bs > 1 else M.copy()
        M.sort_indices()
        M.symmetry = "symmetric"
        return M, D

    def _can_reuse(self, M, D):
        if self._h is None or self._stale or self.reuse_tol <= 0:
            return False
        ip, ix = self._pattern
        if not (np.array_equal(ip, M.indptr) and np.array_equal(ix, M.indices)):
            return False
        ref = self._diag_ref
        return np.linalg.norm(D - ref) <= self.reuse_tol * np.linalg.norm(ref)

    def _setup(self, M, D):
        n = M.shape[0]
        bs = M.blocksize[0] if M.format == "bsr" else 1
        B = self.near_null
        if B is None:
            B = np.kron(np.ones((n // bs, 1)), np.eye(bs))
        elif B.shape[0] != n:
            raise ValueError(f"near_null has {B.shape[0]} rows, the matrix {n}")
        opts = {"symmetry": "symmetric", "strength": "symmetric", "max_coarse": 100,
                "max_levels": 25, "presmoother": _SMOOTHER, "postsmoother": _SMOOTHER}
        opts.update(self.amg_options)
        self._h = None
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"), _seeded():
                warnings.simplefilter("ignore")
                ml = smoothed_aggregation_solver(M, B=B, **opts)
                self._h = _Hierarchy(ml, opts["presmoother"], opts["postsmoother"])
        except (ValueError, ZeroDivisionError, FloatingPointError,
                np.linalg.LinAlgError) as err:
            self._A = None
            raise NotPositiveDefinite(f"AMG setup broke down ({err})") from None
        self.nanalyze += 1
        self._pattern = (M.indptr.copy(), M.indices.copy())
        self._diag_ref = D.copy()
        self._ref_iterations = None
        self._stale = False

    # -- application ---------------------------------------------------------------------

    def precondition(self, r):
        """One V-cycle of the current hierarchy: ``z ~ (A + shift I)^{-1} r``."""
        if self._h is None:
            raise RuntimeError("factor() has not succeeded yet")
        self.nsolve += 1
        return self._h.vcycle(np.asarray(r, dtype=float))

    def matvec(self, x):
        """``(A + shift I) x`` for the matrix of the last successful ``factor``."""
        return self._A @ x

    def solve(self, b):
        """Solve ``(A + shift I) x = b`` by preconditioned CG.

        Raises
        ------
        NotPositiveDefinite
            CG met a direction with ``d.(A + shift I) d <= 0`` or the preconditioner
            turned out not positive definite.
        """
        if self._A is None:
            raise RuntimeError("factor() has not succeeded yet")
        b = np.asarray(b, dtype=float)
        if b.ndim == 2:
            return np.column_stack([self.solve(col) for col in b.T])
        x, its, res = _pcg(self._A, self.precondition, b, self.cg_tol, self.cg_maxiter)
        self.last_cg_iterations = its
        self.last_residual = res
        self.last_converged = res <= self.cg_tol
        self._track(its)
        return x

    def _track(self, its):
        """Mark the hierarchy stale when a reused one needs many more iterations."""
        if self._ref_iterations is None:
            self._ref_iterations = max(its, 10)
        elif self.last_reused and its > self.rebuild_ratio * self._ref_iterations:
            self._stale = True


def _pcg(A, M, b, rtol, maxiter):
    """Preconditioned CG with curvature tests and residual replacement.

    Returns ``(x, iterations, relative residual)``. Without convergence ``x`` is the last
    iterate: the best one in the A-norm of the error, which CG minimises over the Krylov
    space (the residual norm is not monotone: on thin sheets it first grows for tens of
    iterations, so the iterate of smallest residual can be x = 0).
    """
    x = np.zeros_like(b)
    nb = float(np.linalg.norm(b))
    if nb == 0:
        return x, 0, 0.0
    r = b.copy()
    replaced = 0
    z = M(r)
    rz = float(r @ z)
    d = z.copy()
    k = 0
    while k < maxiter:
        if not rz > 0:
            raise NotPositiveDefinite(f"preconditioner not positive definite (r.z = {rz:.3e})")
        Ad = A @ d
        dAd = float(d @ Ad)
        if not dAd > 0:
            raise NotPositiveDefinite(f"non-positive curvature d.Ad = {dAd:.3e} at CG "
                                      f"iteration {k}")
        alpha = rz / dAd
        x += alpha * d
        r -= alpha * Ad
        k += 1
        if np.linalg.norm(r) <= rtol * nb:
            r = b - A @ x  # the recursive residual drifts: check the true one
            if np.linalg.norm(r) <= rtol * nb or replaced >= 3:
                break
            replaced += 1
            z = M(r)
            rz = float(r @ z)
            d = z.copy()
            continue
        z = M(r)
        rz_new = float(r @ z)
        d = z + (rz_new / rz) * d
        rz = rz_new
    return x, k, float(np.linalg.norm(b - A @ x)) / nb
