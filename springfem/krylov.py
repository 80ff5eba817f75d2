"""AMG-preconditioned Krylov solvers for Hessians too large to factorise.

Two objects plug into the drivers the way the sparse Cholesky does:

- :class:`KrylovFactor` has the interface of :class:`springfem.linalg.CholmodFactor`:
  ``factor(A, shift)`` builds a smoothed-aggregation AMG hierarchy (pyamg) on ``A + shift I``
  and ``solve(b)`` runs preconditioned conjugate gradients, raising
  :class:`~springfem.linalg.NotPositiveDefinite` when the matrix shows non-positive
  curvature (how the implicit flow learns that its step must shrink).
- :class:`SteihaugSubproblem` solves the trust-region subproblem of
  :func:`springfem.newton.newton` by Steihaug-Toint truncated CG, preconditioned by the same
  hierarchy, built on ``H + sigma I`` with ``sigma >= 0`` large enough for a positive
  definite preconditioner.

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
  (callers must catch :class:`~springfem.linalg.NotPositiveDefinite` from both), and CG
  can even converge on an indefinite matrix whose negative modes ``b`` hardly excites.
- Steihaug: the preconditioner shift ``sigma``, the forcing term and the Cauchy-point
  safeguard are described in :class:`SteihaugSubproblem`.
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

from springfem.linalg import NotPositiveDefinite, rigid_modes

__all__ = ["KrylovFactor", "SteihaugSubproblem", "rigid_body_modes", "FORCING"]

#: Named forcing terms of :class:`SteihaugSubproblem`: eta(|g|) in ``|r| <= eta |g|``.
FORCING = {
    "superlinear": lambda gn: min(0.5, np.sqrt(gn)),
    "quadratic": lambda gn: min(0.5, gn),
}

#: Smoother used on every level (pyamg's default for smoothed aggregation): symmetric, so
#: the V-cycle is a symmetric preconditioner.
_SMOOTHER = ("block_gauss_seidel", {"sweep": "symmetric"})

#: Relative size below which a coarsest-level eigenvalue counts as round-off.
_COARSE_RTOL = 1e-10


def rigid_body_modes(points, dofs=None):
    """The rigid-body modes of :func:`springfem.linalg.rigid_modes`, restricted to ``dofs``.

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


def _min_block_eigenvalue(D):
    """Smallest eigenvalue over a stack of symmetric diagonal blocks (m, b, b)."""
    if D.shape[0] == 0:
        return np.inf
    return float(np.min(np.linalg.eigvalsh(D)))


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
        lam = _min_block_eigenvalue(D)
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
        bs = _blocksize(n)
        D = _block_diagonal(A, bs) + shift * np.eye(bs)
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


def _blocksize(n):
    """3 (node blocks) when n is a multiple of 3, else 1."""
    return 3 if n % 3 == 0 and n > 0 else 1


def _block_diagonal(A, bs):
    """Diagonal blocks (n / bs, bs, bs) of a sparse matrix (zero where not stored)."""
    m = A.shape[0] // bs
    D = np.empty((m, bs, bs))
    idx = bs * np.arange(m)
    diagonals = {k: A.diagonal(k) for k in range(1 - bs, bs)}
    for a in range(bs):
        for b in range(bs):  # entry (bs i + a, bs i + b) is on diagonal b - a
            D[:, a, b] = diagonals[b - a][idx + min(a, b)]
    return D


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


class SteihaugSubproblem:
    """Trust-region subproblem by preconditioned Steihaug-Toint truncated CG.

    Approximately minimises the model ``m(p) = g.p + 1/2 p.H.p`` subject to ``|p| <= radius``
    (Euclidean norm, as the driver measures it): Nocedal & Wright, *Numerical Optimization*,
    2nd ed., Algorithm 7.2 (Conn, Gould & Toint, *Trust-Region Methods*, Algorithm 7.5.1),
    with the iterate stopping at the boundary when it would leave the region or when the
    search direction has non-positive curvature, and in the interior when
    ``|g + H p| <= eta(|g|) |g|``.

    The preconditioner is one V-cycle of the AMG hierarchy of the shared
    :class:`KrylovFactor` built on ``H + sigma I``. ``sigma`` starts at a round-off floor
    (``1e-12 max|diag H|``), at twice the most negative eigenvalue of a 3 x 3 diagonal block
    when there is one, or at a quarter of the previous call's value; it grows (4x, at least
    to ``1e-4 max|diag H|``) while the factor reports an indefinite matrix or CG finds
    ``r.z <= 0``, and the CG restarts. Since the steps are exact line searches along each
    direction, the model decreases monotonically even if the preconditioner were
    indefinite in directions CG does not test.

    With a preconditioner, the first CG step runs along ``-M g`` rather than ``-g``, so the
    Euclidean Cauchy decrease is not guaranteed by the iteration itself; the Cauchy point
    (one more product with H) is returned instead whenever it gives the larger decrease,
    which keeps the global convergence theory of the driver.

    Parameters
    ----------
    factor : KrylovFactor
        Supplies (and counts) the preconditioner hierarchy; shared with the flow solver.
    forcing : {"superlinear", "quadratic"}, float or callable
        ``eta(|g|)`` of the interior stopping test: ``min(0.5, sqrt|g|)`` (superlinear
        convergence of the outer Newton iteration, default), ``min(0.5, |g|)`` (quadratic),
        a constant, or a function of ``|g|`` (Euclidean norm). Never below the factor's
        ``cg_tol``.
    maxiter : int, optional
        CG iterations per subproblem (default: the factor's ``cg_maxiter``).
    cauchy_safeguard : bool
        Return the Cauchy point when it decreases the model more.

    Attributes
    ----------
    nfactor : int
        Preconditioner setups so far (those of the shared factor).
    last_iterations : int
        CG iterations of the last call.
    ncauchy : int
        Calls answered by the Cauchy point.
    """

    def __init__(self, factor, forcing="superlinear", maxiter=None, cauchy_safeguard=True):
        self.factor = factor
        if isinstance(forcing, str):
            if forcing not in FORCING:
                raise ValueError(f"forcing must be one of {sorted(FORCING)}, a number or a "
                                 f"callable, got {forcing!r}")
            forcing = FORCING[forcing]
        elif not callable(forcing):
            eta = float(forcing)
            forcing = lambda gn: eta  # noqa: E731
        self.forcing = forcing
        self.maxiter = maxiter
        self.cauchy_safeguard = cauchy_safeguard
        self.last_iterations = 0
        self.ncauchy = 0
        self._hint = None

    @property
    def nfactor(self):
        """Preconditioner setups performed so far."""
        return self.factor.nfactor

    def solve(self, H, g, radius):
        """Return ``(p, hits_boundary, sigma)`` for ``min g.p + 1/2 p.H.p``, ``|p| <= radius``."""
        g = np.asarray(g, dtype=float)
        gn = float(np.linalg.norm(g))
        if gn == 0:
            self.last_iterations = 0
            return np.zeros_like(g), False, 0.0
        scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
        sigma = self._first_shift(H, scale)
        for _ in range(60):
            try:
                self.factor.factor(H, sigma)
            except NotPositiveDefinite:
                sigma = max(4.0 * sigma, 1e-4 * scale)
                continue
            out = self._truncated_cg(H, g, gn, radius)
            if out is not None:
                break
            sigma = max(4.0 * sigma, 1e-4 * scale)
        else:
            raise NotPositiveDefinite("no shift gave a positive definite preconditioner")
        self._hint = sigma / 4 if sigma > 1e-12 * scale else None
        p, hits = out
        if self.cauchy_safeguard:
            pc, hits_c = _cauchy_point(H, g, gn, radius)
            if _model(H, g, pc) < _model(H, g, p):
                self.ncauchy += 1
                p, hits = pc, hits_c
        return p, hits, float(sigma)

    def _first_shift(self, H, scale):
        """Round-off floor, raised above the diagonal blocks' and the previous call's needs."""
        sigma = 1e-12 * scale
        lam = _min_block_eigenvalue(_block_diagonal(H, _blocksize(H.shape[0])))
        if lam <= 0:
            sigma = max(sigma, -2.0 * lam, 1e-4 * scale)
        if self._hint is not None:
            sigma = max(sigma, self._hint)
        return sigma

    def _truncated_cg(self, H, g, gn, radius):
        """Steihaug-Toint CG from p = 0; None if the preconditioner is not positive."""
        M = self.factor.precondition
        eta = max(float(self.forcing(gn)), self.factor.cg_tol)
        tol = eta * gn
        maxiter = self.factor.cg_maxiter if self.maxiter is None else int(self.maxiter)
        p = np.zeros_like(g)
        r = g.copy()  # gradient of the model at p: g + H p
        z = M(r)
        rz = float(r @ z)
        d = -z
        for k in range(maxiter):
            self.last_iterations = k
            if not (rz > 0 and np.isfinite(rz)):
                return None
            Hd = H @ d
            dHd = float(d @ Hd)
            if dHd <= 0:  # negative curvature: to the boundary along d (Alg. 7.2)
                return p + _best_boundary_step(p, d, r, dHd, radius) * d, True
            alpha = rz / dHd
            p_next = p + alpha * d
            if np.linalg.norm(p_next) >= radius:  # leaves the region: stop on the boundary
                return p + _boundary_step(p, d, radius) * d, True
            p = p_next
            r = r + alpha * Hd
            if np.linalg.norm(r) <= tol:
                self.last_iterations = k + 1
                return p, False
            z = M(r)
            rz_new = float(r @ z)
            d = -z + (rz_new / rz) * d
            rz = rz_new
        self.last_iterations = maxiter
        return p, False


def _model(H, g, p):
    """Quadratic model g.p + 1/2 p.H.p."""
    return float(g @ p + 0.5 * (p @ (H @ p)))


def _boundary_step(p, d, radius):
    """The tau >= 0 with |p + tau d| = radius, for |p| <= radius."""
    dd, pd, pp = float(d @ d), float(p @ d), float(p @ p)
    disc = np.sqrt(max(pd * pd + dd * (radius * radius - pp), 0.0))
    # (-pd + disc) / dd written without cancellation
    return (radius * radius - pp) / (pd + disc) if pd > 0 else (disc - pd) / dd


def _best_boundary_step(p, d, r, dHd, radius):
    """Of the two boundary points p + tau d, the tau with the lower model value."""
    dd, pd, pp = float(d @ d), float(p @ d), float(p @ p)
    disc = np.sqrt(max(pd * pd + dd * (radius * radius - pp), 0.0))
    rd = float(r @ d)
    taus = ((-pd + disc) / dd, (-pd - disc) / dd)
    return min(taus, key=lambda t: t * rd + 0.5 * t * t * dHd)


def _cauchy_point(H, g, gn, radius):
    """Minimiser of the model along -g within the region (N&W eq. (4.11)-(4.12))."""
    gHg = float(g @ (H @ g))
    tau = 1.0 if gHg <= 0 else min(1.0, gn ** 3 / (radius * gHg))
    return -(tau * radius / gn) * g, tau == 1.0
