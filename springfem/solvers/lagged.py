"""A lagged preconditioner: the factor of an earlier shifted Hessian, reused across iterations.

:class:`LaggedPreconditioner` keeps the factorisation of ``H_j + sigma_j I`` (or, on the
Krylov backend, the AMG hierarchy built on it) from some earlier iterate ``j`` and applies

    M^{-1} r = c_j (H_j + sigma_j I)^{-1} r,     c_j = max|diag H_j|,

so that ``M = (H_j + sigma_j I) / c_j`` is positive definite and dimensionless (its norm
``|p|_M`` has units of length and is about the Euclidean norm along stiff directions, much
smaller along soft ones). It is refreshed only when its user says so (a PCG solve needed too
many iterations or stalled), or when someone else refactorised the shared factor object.

In place of ``H_j`` the factor may be of another matrix of the same iterate, such as the
sum of its element Hessians projected onto the positive semidefinite cone
(:class:`LaggedNewtonCG` ``matrix``; :meth:`springfem.Model.projected_hessian`).

The shift is the smallest of a geometric ladder ``sigma, 4 sigma, 16 sigma, ...`` that
factorises, started at ``SHIFT_START`` times the largest diagonal the first time and at a
quarter of the last successful shift afterwards (never below the start): ``M`` is positive
definite while ``H_k`` itself may be indefinite.

:class:`LaggedNewtonCG` is the trust-region subproblem of :func:`springfem.solvers.newton.newton`
solved by Steihaug-Toint truncated PCG in the norm of ``M`` (Conn, Gould & Toint,
*Trust-Region Methods*, 2000, algorithm 7.5.1; Nocedal & Wright, *Numerical Optimization*,
2nd ed., section 7.2). :func:`pcg` solves ``(H + s I) x = b`` for the implicit flow with the
same preconditioner.
"""

from __future__ import annotations

import numpy as np

from springfem.solvers.linalg import NotPositiveDefinite

__all__ = ["LaggedPreconditioner", "LaggedNewtonCG", "ShiftedPCG", "pcg", "steihaug", "SHIFT_START",
           "LADDER"]

#: First shift of the first ladder, times the largest Hessian diagonal.
SHIFT_START = 1e-8
#: Ratio between successive shifts of a ladder.
LADDER = 4.0
#: Rungs tried before giving up (4^40 ~ 1e24 times the start).
MAX_RUNGS = 40


class LaggedPreconditioner:
    """The factor of an earlier ``H_j + sigma_j I``, scaled to ``M = (H_j + sigma_j I) / c_j``.

    Parameters
    ----------
    factor : springfem.solvers.linalg.CholmodFactor, ScipyFactor or
    springfem.solvers.krylov.KrylovFactor
        Factorises and (direct backends) solves, or builds an AMG hierarchy and applies one
        V-cycle (``krylov``). Shared with other users: a ``factor`` call by anyone else makes
        this preconditioner stale (it is refactorised at its next use).

    Attributes
    ----------
    sigma : float
        Shift of the current factor (units of k).
    c : float
        Its scale ``max|diag H_j|`` (units of k).
    nrefresh : int
        Successful refreshes so far.
    nsolve : int
        Applications of ``M^{-1}`` so far.
    """

    def __init__(self, factor):
        self.factor = factor
        self.direct = getattr(factor, "name", "") != "krylov"
        self.sigma = np.nan
        self.c = 1.0
        self.stale = True
        self.nrefresh = 0
        self.nsolve = 0
        self._H = None
        self._stamp = None
        self._last = None  # last successful shift relative to its scale

    @property
    def nfactor(self):
        """Factorisations (or AMG setups) of the shared factor so far, failed ones included."""
        return self.factor.nfactor

    def valid(self):
        """Whether the current factor may be used (not stale, not overwritten by others)."""
        return not self.stale and self._stamp == self.factor.nfactor

    def refresh(self, H, shift=0.0, bump=False):
        """Factorise ``H + (shift + sigma) I`` with the smallest ladder ``sigma`` that works.

        Parameters
        ----------
        H : scipy.sparse matrix, shape (n, n)
        shift : float
            Fixed part of the shift (e.g. ``1/dt`` of a flow step), not scaled by the ladder.
        bump : bool
            Start the ladder one rung above the last success (the last factor turned out
            not positive definite in use, as an AMG V-cycle can).
        """
        scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
        rel = SHIFT_START if self._last is None else max(SHIFT_START, self._last / LADDER)
        if bump and self._last is not None:
            rel = self._last * LADDER
        for _ in range(MAX_RUNGS):
            try:
                self.factor.factor(H, shift + rel * scale)
                break
            except NotPositiveDefinite:
                rel *= LADDER
        else:
            raise NotPositiveDefinite("no shift of the ladder made the Hessian factorisable")
        self._last = rel
        self.sigma = shift + rel * scale
        self.c = scale
        self._H = H
        self._stamp = self.factor.nfactor
        self.stale = False
        self.nrefresh += 1

    def apply(self, r):
        """``M^{-1} r``: one solve with the factor (one V-cycle on the Krylov backend)."""
        self.nsolve += 1
        z = self.factor.solve(r) if self.direct else self.factor.precondition(r)
        return self.c * z

    def norm(self, p):
        """``|p|_M = sqrt(p.(H_j + sigma_j I).p / c_j)``, computed directly (one product);
        the Euclidean norm before the first factorisation."""
        if self._H is None:
            return float(np.linalg.norm(p))
        return float(np.sqrt(max(p @ (self._H @ p) + self.sigma * (p @ p), 0.0) / self.c))


class LaggedNewtonCG:
    """Trust-region subproblem by Steihaug-Toint PCG in the norm of a lagged preconditioner.

    Approximately minimises ``m(p) = g.p + 1/2 p.H.p`` subject to ``|p|_M <= radius`` for the
    *current* Hessian ``H``, ``M`` the :class:`LaggedPreconditioner`. PCG from ``p = 0``
    stops on a direction of non-positive curvature (then it steps to the boundary along it,
    to the root of lower model value: how saddles are left), when the next iterate would
    leave the region (to the boundary), or in the interior at ``|g + H p| <= eta |g|`` with
    ``eta = min(eta_max, sqrt|g|)`` (superlinear convergence of the outer iteration). The
    M-norms ``p.M.p``, ``p.M.d`` and ``d.M.d`` follow from the CG recurrences (Conn, Gould &
    Toint, section 7.5.1): no product with ``M`` is needed.

    The preconditioner is refactorised at the first call and after a call that took more
    than ``refresh`` iterations or stalled (reached ``maxiter``, or ``r.M^{-1}r <= 0``,
    which only an AMG V-cycle can give).

    Parameters
    ----------
    factor : springfem.solvers.linalg.CholmodFactor, ScipyFactor or
    springfem.solvers.krylov.KrylovFactor
    refresh : int, optional
        Iterations above which the next call refactorises. Default 20 on direct backends,
        none on ``krylov`` (the hierarchy is rebuilt only when PCG stalls).
    maxiter : int, optional
        PCG iterations per call. Default 40 on direct backends, the factor's ``cg_maxiter``
        on ``krylov``.
    eta_max : float
        Largest relative residual of the interior stop.
    force_unit : float
        The unit ``k a`` the gradient is measured in for the forcing term
        ``min(eta_max, sqrt(|g| / force_unit))``, so that the same sheet at any scale takes the
        same steps.
    matrix : callable, optional
        ``matrix(u) -> A`` (sparse, n x n, symmetric; positive semidefinite or nearly so,
        the shift ladder covering the rest): the matrix the preconditioner factorises at
        the unknowns ``u`` of the refresh, in place of the Hessian; e.g. the
        projected-element Hessian
        (:meth:`springfem.energy.problem.Problem.projected_hessian`), which gives each
        region of the sheet its own curvature where ``H + sigma I`` shifts them all by the
        most negative one. :meth:`solve` then needs ``u``.

    Attributes
    ----------
    nfactor : int
        Factorisations so far (of the shared factor).
    nsolve : int
        Preconditioner applications so far.
    last_iterations : int
        PCG iterations of the last call.
    last_exit : str
        How the last call ended: ``"interior"``, ``"boundary"``, ``"negative curvature"``
        or ``"iteration cap"``.
    last_norm : float
        ``|p|_M`` of the last step returned (from the recurrences).
    """

    def __init__(self, factor, refresh=None, maxiter=None, eta_max=0.1, force_unit=1.0,
                 matrix=None):
        self.precond = LaggedPreconditioner(factor)
        self.matrix = matrix
        self.force_unit = float(force_unit)
        self.factor = factor
        self.direct = direct = self.precond.direct
        self.refresh = (20 if direct else None) if refresh is None else int(refresh)
        if maxiter is None:
            maxiter = 40 if direct else getattr(factor, "cg_maxiter", 2000)
        self.maxiter = int(maxiter)
        self.eta_max = float(eta_max)
        self.last_iterations = 0
        self.last_exit = None
        self.last_norm = 0.0
        self._last_p = None
        self._ref_iterations = None

    @property
    def nfactor(self):
        """Factorisations so far (of the shared factor)."""
        return self.precond.nfactor

    @property
    def nsolve(self):
        """Preconditioner applications so far."""
        return self.precond.nsolve

    @property
    def needs_point(self):
        """Whether :meth:`solve` needs the unknowns ``u`` (a ``matrix`` was given)."""
        return self.matrix is not None

    def norm(self, p):
        """The trust-region norm ``|p|_M`` (from the recurrences for the last step returned)."""
        if p is self._last_p:
            return self.last_norm
        return self.precond.norm(p)

    def solve(self, H, g, radius, u=None):
        """Return ``(p, hits_boundary, sigma)`` for ``min g.p + 1/2 p.H.p``, ``|p|_M <= radius``.

        ``u``, the unknowns ``H`` and ``g`` belong to, is needed with a ``matrix``.
        """
        g = np.asarray(g, dtype=float)
        if self.matrix is not None and u is None:
            raise ValueError("a LaggedNewtonCG with a preconditioning matrix needs the "
                             "unknowns u of every solve")
        bump = False
        A = None
        for _ in range(MAX_RUNGS):
            if bump or not self.precond.valid():
                if A is None:
                    A = H if self.matrix is None else self.matrix(u)
                self.precond.refresh(A, bump=bump)
                self._ref_iterations = None
            out = steihaug(H, g, radius, self.precond.apply, self.maxiter, self.eta_max,
                           self.force_unit)
            if out is not None:
                break
            bump = True  # M^{-1} not positive definite: a larger shift
        else:
            raise NotPositiveDefinite("no shift gave a positive definite preconditioner")
        p, hits, its, pMp, converged, self.last_exit = out
        self.last_iterations = its
        if self._ref_iterations is None:
            self._ref_iterations = max(its, 10)
        stalled = not converged and not hits
        if self.refresh is not None:
            stalled = stalled or its > self.refresh
        elif self._ref_iterations is not None:
            stalled = stalled or its > 2 * self._ref_iterations
        if stalled:
            self.precond.stale = True
        self.last_norm = float(np.sqrt(max(pMp, 0.0)))
        self._last_p = p
        return p, hits, float(self.precond.sigma)


def steihaug(H, g, radius, Minv, maxiter, eta_max=0.1, force_unit=1.0):
    """Steihaug-Toint PCG for ``min g.p + 1/2 p.H.p``, ``|p|_M <= radius``.

    Parameters
    ----------
    H : sparse matrix or LinearOperator, shape (n, n)
    g : ndarray, shape (n,)
    radius : float
        Trust radius in the norm of ``M``.
    Minv : callable
        ``r -> M^{-1} r`` for a symmetric positive definite ``M``.
    maxiter : int
    eta_max : float
        Interior stop at ``|g + H p| <= min(eta_max, sqrt(|g| / force_unit)) |g|``.
    force_unit : float
        Unit of the gradient (``k a``) in the forcing term.

    Returns
    -------
    tuple or None
        ``(p, hits_boundary, iterations, p.M.p, converged, exit)``, ``exit`` one of
        ``"interior"``, ``"boundary"``, ``"negative curvature"``, ``"iteration cap"``; None
        when ``r.M^{-1}r <= 0`` (``M^{-1}`` is not positive definite).
    """
    gn = float(np.linalg.norm(g))
    p = np.zeros_like(g)
    if gn == 0:
        return p, False, 0, 0.0, True, "interior"
    tol = min(eta_max, np.sqrt(gn / force_unit)) * gn
    r = g.copy()  # model gradient g + H p
    z = Minv(r)
    rz = float(r @ z)
    d = -z
    pMp, pMd, dMd = 0.0, 0.0, rz
    r2 = radius * radius
    for k in range(maxiter):
        if not (rz > 0 and np.isfinite(rz)):
            return None
        Hd = H @ d
        dHd = float(d @ Hd)
        if dHd <= 0:  # negative curvature: to the boundary, the root of lower model value
            taus = _boundary_roots(pMp, pMd, dMd, r2)
            rd = float(r @ d)
            tau = min(taus, key=lambda t: t * rd + 0.5 * t * t * dHd)
            return (p + tau * d, True, k + 1, pMp + 2 * tau * pMd + tau * tau * dMd,
                    False, "negative curvature")
        alpha = rz / dHd
        pMp_next = pMp + 2 * alpha * pMd + alpha * alpha * dMd
        if pMp_next >= r2:  # leaves the region: stop on its boundary
            tau = _boundary_roots(pMp, pMd, dMd, r2)[0]
            return p + tau * d, True, k + 1, r2, False, "boundary"
        p = p + alpha * d
        r = r + alpha * Hd
        pMp = pMp_next
        if np.linalg.norm(r) <= tol:
            return p, False, k + 1, pMp, True, "interior"
        z = Minv(r)
        rz_new = float(r @ z)
        beta = rz_new / rz
        pMd = beta * (pMd + alpha * dMd)
        dMd = rz_new + beta * beta * dMd
        d = -z + beta * d
        rz = rz_new
    return p, False, maxiter, pMp, False, "iteration cap"


def _boundary_roots(pp, pd, dd, r2):
    """Roots ``tau+ >= 0 >= tau-`` of ``pp + 2 tau pd + tau^2 dd = r2`` (for ``pp <= r2``)."""
    disc = np.sqrt(max(pd * pd + dd * (r2 - pp), 0.0))
    # (-pd + disc) / dd written without cancellation
    hi = (r2 - pp) / (pd + disc) if pd > 0 else (disc - pd) / dd
    return hi, (-pd - disc) / dd


def pcg(A, b, Minv, rtol, maxiter):
    """Preconditioned CG for a symmetric ``A x = b``; raises on non-positive curvature.

    Parameters
    ----------
    A : sparse matrix or LinearOperator, shape (n, n)
    b : ndarray, shape (n,)
    Minv : callable
        ``r -> M^{-1} r``, symmetric positive definite.
    rtol : float
        Stop at ``|b - A x| <= rtol |b|`` (the true residual, recomputed at the end).
    maxiter : int

    Returns
    -------
    x : ndarray, shape (n,)
    iterations : int
    converged : bool

    Raises
    ------
    NotPositiveDefinite
        ``d.A d <= 0`` for a CG direction (``A`` is not positive definite) or
        ``r.M^{-1} r <= 0``.
    """
    x = np.zeros_like(b)
    nb = float(np.linalg.norm(b))
    if nb == 0:
        return x, 0, True
    r = b.copy()
    z = Minv(r)
    rz = float(r @ z)
    d = z.copy()
    for k in range(maxiter):
        if not (rz > 0 and np.isfinite(rz)):
            raise NotPositiveDefinite(f"preconditioner not positive definite (r.z = {rz:.3e})")
        Ad = A @ d
        dAd = float(d @ Ad)
        if not dAd > 0:
            raise NotPositiveDefinite(f"non-positive curvature d.Ad = {dAd:.3e}")
        alpha = rz / dAd
        x += alpha * d
        r -= alpha * Ad
        if np.linalg.norm(r) <= rtol * nb:
            r = b - A @ x  # the recursive residual drifts: judge by the true one
            if np.linalg.norm(r) <= rtol * nb:
                return x, k + 1, True
        z = Minv(r)
        rz_new = float(r @ z)
        d = z + (rz_new / rz) * d
        rz = rz_new
    return x, maxiter, False


class _Shifted:
    """The operator ``H + s I`` (products only)."""

    def __init__(self, H, s):
        self.H, self.s = H, s

    def __matmul__(self, x):
        return self.H @ x + self.s * x


class ShiftedPCG:
    """Solve ``(H + s I) x = b`` by PCG preconditioned with the factor of an earlier
    ``H_j + s_j I`` (the implicit flow's steps, ``s = 1/dt``).

    The factor is renewed when ``s`` has moved by more than a factor ``ratio`` from ``s_j``,
    after a solve that took more than ``refresh`` iterations, and at once when a solve does
    not reach ``rtol`` within ``maxiter`` iterations (it is then redone with the new factor,
    which solves it in one or two iterations).

    Parameters
    ----------
    factor : springfem.solvers.linalg.CholmodFactor or ScipyFactor
        Used by this solver alone (a factorisation by anyone else would replace it).
    rtol : float
        Relative residual ``|b - (H + s I) x| <= rtol |b|`` of every solve.
    refresh, maxiter : int
    ratio : float

    Attributes
    ----------
    nfactor, nsolve : int
        Factorisations and solves with the factor (PCG iterations) so far.
    """

    def __init__(self, factor, rtol=1e-10, refresh=20, maxiter=40, ratio=4.0):
        self.factor = factor
        self.rtol, self.refresh, self.maxiter, self.ratio = float(rtol), refresh, maxiter, ratio
        self._s = None  # shift of the factor
        self._stale = True
        self._A = None
        self._H = None

    @property
    def nfactor(self):
        return self.factor.nfactor

    @property
    def nsolve(self):
        return getattr(self.factor, "nsolve", 0)

    def prepare(self, H, s):
        """Use ``H + s I`` from now on; refactorise if the factor is too far from it.

        Raises
        ------
        NotPositiveDefinite
            The refactorisation found ``H + s I`` indefinite.
        """
        far = self._s is None or not (1 / self.ratio <= s / self._s <= self.ratio)
        self._H, self._A = H, _Shifted(H, s)
        if self._stale or far:
            self._factorise(H, s)

    def _factorise(self, H, s):
        self._stale = True
        self.factor.factor(H, s)
        self._s, self._stale = s, False

    def solve(self, b):
        """``x`` with ``|b - (H + s I) x| <= rtol |b|``; raises NotPositiveDefinite on
        non-positive curvature."""
        x, its, ok = pcg(self._A, b, self.factor.solve, self.rtol, self.maxiter)
        if not ok:
            self._factorise(self._H, self._A.s)
            x, its, ok = pcg(self._A, b, self.factor.solve, self.rtol, self.maxiter)
        if its > self.refresh:
            self._stale = True
        return x

    def newton_step_estimate(self, H, g, rtol=0.1):
        """A rough Newton step ``-H^{-1} g`` by PCG with the current factor, or None when
        PCG did not converge; raises NotPositiveDefinite on non-positive curvature."""
        if self._s is None or self._stale:
            return None
        x, _, ok = pcg(H, -g, self.factor.solve, rtol, self.maxiter)
        return x if ok else None
