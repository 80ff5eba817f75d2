"""Trust-region Newton: the driver, and the exact shifted-Cholesky subproblem.

The driver takes the subproblem as an object. By default (:mod:`springfem.solvers.relaxation`) it is
:class:`springfem.solvers.lagged.LaggedNewtonCG`, Steihaug-Toint PCG on the current Hessian in the
norm of a lagged factor; :class:`DirectSubproblem` here solves ``(H + lambda I) p = -g``
exactly at every iteration (Nocedal & Wright, *Numerical Optimization*, 2nd ed., section
4.3): ``lambda`` is the smallest shift, starting from a tiny floor that regularises the
rigid-body zero modes of free sheets, for which the factorisation succeeds (raised when the
sparse Cholesky reports an indefinite matrix) and ``|p| <= radius`` (a few Newton steps on
the secular equation 1/|p(lambda)| = 1/radius, equation (4.44), then the step is scaled onto
the boundary). The symbolic analysis of the factorisation is done once; each iteration
refactorises numerically.

The radius follows the ratio ``rho = actual / predicted`` decrease, equation (4.4), in the
subproblem's norm; a rejected step is first retried at half and a quarter of its length
along the same direction (energy evaluations only, an Armijo-type test on the model), which
spares the work of a new subproblem (benchmarks/RELAX.md, "Two defaults of the solvers").
Trial points are evaluated without the Hessian, which is assembled only where a step is
taken (benchmarks/RELAX.md, "What each change bought", measured 2026-12-17).
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy.sparse.linalg import lobpcg

from springfem.solvers.linalg import NotPositiveDefinite
from springfem.solvers.record import Recorder, counted
from springfem.solvers.spectrum import lowest_modes

__all__ = ["newton", "DirectSubproblem"]

#: Relative floor of the shift (times the largest Hessian diagonal).
SHIFT_FLOOR = 1e-12
#: First shift tried once the floor is found indefinite (times the largest diagonal).
SHIFT_START = 1e-4


class DirectSubproblem:
    """Solve the trust-region subproblem with a sparse factorisation of ``H + lambda I``.

    Parameters
    ----------
    factor : springfem.solvers.linalg.CholmodFactor or ScipyFactor
        Reused across calls (symbolic analysis once per pattern).
    max_factor : int
        Factorisations allowed per subproblem; then the best step found is taken (scaled onto
        the boundary if it was too long).
    tol : float
        A step with ``(1 - tol) radius <= |p| <= (1 + tol) radius`` counts as on the boundary.
    """

    #: A direct factorisation: the saddle test factorises, see :func:`negative_curvature`.
    direct = True

    def __init__(self, factor, max_factor=4, tol=0.5):
        self.factor = factor
        self.max_factor = max_factor
        self.tol = tol
        self._hint = None  # shift to start from after an indefinite iteration
        self.last_iterations = 0  # factorisations of the last call
        self.last_exit = None

    @property
    def nfactor(self):
        """Factorisations performed so far."""
        return self.factor.nfactor

    def solve(self, H, g, radius):
        """Return ``(p, hits_boundary, lam)`` for the model ``g.p + 1/2 p.H.p``, ``|p| <= radius``.

        The shift is bracketed: ``lo`` is the largest shift known to be too small (the
        factorisation failed, or the step was too long), ``hi`` the smallest known to give a
        step well inside the region. Between them it moves by Newton steps on the secular
        equation, safeguarded by geometric bisection (More & Sorensen 1983).
        """
        scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
        floor = SHIFT_FLOOR * scale
        lam = floor if self._hint is None else max(floor, self._hint)
        lo, hi = 0.0, np.inf
        inside = outside = None
        tries, start = 0, self.factor.nfactor
        for _ in range(self.max_factor + 60):
            if tries >= self.max_factor and (inside or outside):
                break
            tries += 1
            try:
                self.factor.factor(H, lam)
            except NotPositiveDefinite:
                lo = lam
                if np.isfinite(hi):
                    lam = np.sqrt(lo * hi)
                else:  # no factorisable shift known yet: grow until one is found
                    lam = max(4.0 * lam, SHIFT_START * scale)
                continue
            p = self.factor.solve(-g)
            pn = np.linalg.norm(p)
            if pn <= radius * (1 + 1e-8):
                inside = (p, lam)
                if lam <= floor or pn >= (1 - self.tol) * radius:
                    break
                hi = lam
            else:
                outside = (p * (radius / pn), lam)
                if pn <= (1 + self.tol) * radius:
                    break
                lo = lam
            # Newton step on 1/|p| - 1/radius, |q|^2 = p.(H + lam I)^{-1} p (eq. 4.44)
            qn2 = float(p @ self.factor.solve(p))
            new = lam + (pn * pn / qn2) * (pn - radius) / radius
            if lo == 0.0 and new <= floor:
                new = floor
            lo_safe = lo if lo > 0 else floor
            stalled = lo > 0 and np.isfinite(hi) and new - lo < 1e-3 * (hi - lo)
            if not (lo_safe < new < hi) or stalled:
                new = np.sqrt(lo_safe * hi) if np.isfinite(hi) else 4.0 * lam
            lam = new
        if inside is not None and (outside is None or inside[1] <= floor):
            p, lam = inside
            hits = np.linalg.norm(p) >= (1 - self.tol) * radius
        elif outside is not None:
            (p, lam), hits = outside, True
        else:
            raise NotPositiveDefinite("no shift tried made the Hessian factorisable")
        self._hint = lam / 2 if lam > floor else None
        self.last_iterations = self.factor.nfactor - start
        self.last_exit = "boundary" if hits else "interior"
        return p, hits, lam

    def norm(self, p):
        """The trust-region norm: Euclidean."""
        return float(np.linalg.norm(p))


#: Fractions of a rejected step tried along its direction before the region shrinks: on
#: random sheets from flat they cut the iterations 1.3x (100 nodes) to 1.8x (1024 nodes)
#: and the time by about 10 % from 400 nodes (benchmarks/RELAX.md, "Two defaults of the
#: solvers", measured 2026-12-22).
BACKTRACK = (0.5, 0.25)
#: Steps along negative curvature allowed when the gradient test passes at a saddle.
MAX_SADDLE_KICKS = 50
#: An eigenvalue below ``-SADDLE_TOL * max|diag H|`` makes a stationary point a saddle.
SADDLE_TOL = 1e-10
#: ... or below ``-SADDLE_NOISE * gtol / a``: residual forces of size gtol leave compressed
#: springs with a negative geometric stiffness of about ``gtol / a``, which is no saddle.
SADDLE_NOISE = 100.0


def negative_curvature(H, subproblem, noise=0.0):
    """A unit direction of negative curvature of ``H``, or None when H is positive semidefinite.

    Checked where the gradient test passes, so that a stationary point which is a saddle
    (e.g. an exactly flat frustrated sheet, whose gradient has no out-of-plane part) is not
    reported as a minimum. With a direct factorisation: H + floor I is factorised (one
    factorisation), and only if that fails is the lowest eigenvector computed
    (:func:`springfem.solvers.spectrum.lowest_modes`). With the Krylov backend: a seeded LOBPCG
    estimate of the lowest eigenpair.

    Parameters
    ----------
    H : scipy.sparse.csr_matrix, shape (n, n)
    subproblem : DirectSubproblem, springfem.solvers.lagged.LaggedNewtonCG or
        springfem.solvers.krylov.SteihaugSubproblem (``direct`` says whether its factor factorises)
    noise : float
        Curvature that residual forces of the size of the gradient tolerance can create
        (about ``gtol / a``, units of k): eigenvalues above ``-SADDLE_NOISE * noise`` (and
        above ``-SADDLE_TOL * max|diag H|``) count as zero.

    Returns
    -------
    ndarray, shape (n,), or None
    """
    scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
    factor = getattr(subproblem, "factor", None)
    n = H.shape[0]
    if getattr(subproblem, "direct", False):
        try:
            factor.factor(H, SHIFT_FLOOR * scale)
            return None
        except NotPositiveDefinite:
            pass
        w, V = lowest_modes(H, k=1, backend=factor.name)
    else:
        if n < 8:
            w, V = np.linalg.eigh(H.toarray())
        else:
            X = np.random.default_rng(0).standard_normal((n, 1))
            with warnings.catch_warnings():  # an unconverged estimate is still a bound
                warnings.simplefilter("ignore")
                w, V = lobpcg(H, X, largest=False, maxiter=200, tol=1e-6)
    if w[0] >= -max(SADDLE_TOL * scale, SADDLE_NOISE * noise):
        return None
    v = np.asarray(V[:, 0], dtype=float)
    return v / np.linalg.norm(v)


def stop_status(gn, gtol_abs, nit, maxiter):
    """0 when converged (gradient max-norm ``gn <= gtol_abs``), 1 at ``maxiter``, else None."""
    if gn <= gtol_abs:
        return 0
    if nit >= maxiter:
        return 1
    return None


def _pred(g, H, p):
    """Predicted decrease of the quadratic model, -(g.p + 1/2 p.H.p)."""
    return -(g @ p + 0.5 * p @ (H @ p))


def newton(problem, u0, subproblem, *, gtol_abs=1e-10, maxiter=1000, radius=None,
           max_radius=None, eta=1e-4, callback=None, method="newton", backend="",
           escape_saddles=True):
    """Minimise ``problem`` from ``u0`` with trust-region Newton.

    Parameters
    ----------
    problem : springfem.energy.problem.Problem
        Provides ``evaluate(u, order)``, ``full(u)``, ``n`` and ``scale`` (typical length).
    u0 : ndarray, shape (n,)
        Start (reduced unknowns).
    subproblem : DirectSubproblem, springfem.solvers.lagged.LaggedNewtonCG or SteihaugSubproblem
        ``solve(H, g, radius) -> (p, hits_boundary, shift)``, ``nfactor`` and optionally
        ``norm(p)``, the norm in which the trust region is measured (default Euclidean).
    gtol_abs : float
        Convergence when the gradient max-norm is <= gtol_abs (absolute: energy / length).
    maxiter : int
        Maximum number of iterations.
    radius, max_radius : float, optional
        Initial and largest trust radius (in the subproblem's norm over all unknowns, units
        of length: Euclidean, or the lagged preconditioner's ``|p|_M``).
        Defaults: ``0.1 a sqrt(n / 3)``, and the larger of 1000 times that and 10 times the
        start's extent (the root sum of squared node distances from their centroid), ``a``
        the problem's scale.
    eta : float
        Steps with ``rho <= eta`` are rejected.
    callback : callable, optional
        ``callback(intermediate_result)`` after every iteration; a true return value or
        StopIteration stops the run (status 3).
    escape_saddles : bool
        Where the gradient test passes, check the curvature (:func:`negative_curvature`) and
        step off a saddle along its negative-curvature direction; after
        ``MAX_SADDLE_KICKS`` such steps the run stops with status 5. False accepts any
        stationary point (e.g. the flat branch of a periodic cell under compression).

    Returns
    -------
    RelaxResult
    """
    problem = counted(problem)
    rec = Recorder(problem, method, backend, gtol_abs, callback,
                   counts=lambda: (subproblem.nfactor, _nsolve(subproblem)))
    norm = getattr(subproblem, "norm", np.linalg.norm)
    u = np.array(u0, dtype=float)
    base = 0.1 * problem.scale * np.sqrt(max(problem.n, 3) / 3)
    radius = base if radius is None else float(radius)
    if max_radius is None:  # room for a start far larger than its minimum, too
        x = problem.full(u).reshape(-1, 3)
        extent = float(np.linalg.norm(x - x.mean(axis=0)))
        max_radius = max(1e3 * base, 10.0 * extent)
    max_radius = float(max_radius)
    E, g, H = problem.evaluate(u, 2)
    _check_finite(E, g, "the start")
    gn = np.max(np.abs(g), initial=0.0)
    rec.start(E, gn, radius, 0.0)
    status, nit, rejected, kicks = None, 0, 0, 0
    while status is None:
        status = stop_status(gn, gtol_abs, nit, maxiter)
        v = None
        if status == 0 and escape_saddles:
            v = negative_curvature(H, subproblem, gtol_abs / problem.scale)
            if v is None:
                break
            if kicks >= MAX_SADDLE_KICKS:
                status = 5
                break
            status, kicks = None, kicks + 1
        elif status is not None:
            break
        if v is None:
            at = {"u": u} if getattr(subproblem, "needs_point", False) else {}
            p, hits, lam = subproblem.solve(H, g, radius, **at)
            step = {"inner": getattr(subproblem, "last_iterations", np.nan),
                    "exit": getattr(subproblem, "last_exit", None) or np.nan}
        else:  # a saddle: step onto the boundary along the negative-curvature direction
            v = v / norm(v)
            p, hits, lam = radius * (v if g @ v <= 0 else -v), True, 0.0
            step = {"exit": "saddle"}
        pn = norm(p)
        pred = _pred(g, H, p)
        E1, g1, _ = problem.evaluate(u + p, 1)  # the Hessian only once the step is taken
        if not (np.isfinite(E1) and np.all(np.isfinite(g1))):
            rho = -np.inf
        elif abs(E - E1) <= 1e3 * np.finfo(float).eps * max(abs(E), abs(E1), 1e-300):
            # Energy change lost in round-off: judge the step by the gradient instead.
            rho = 1.0 if np.max(np.abs(g1)) < gn else 0.0
        else:
            rho = (E - E1) / pred if pred > 0 else -np.inf
        if rho <= eta and np.isfinite(E1):
            # Rejected: before shrinking the region and factorising again, try the shorter
            # steps alpha p along the same direction (energy only, no factorisation).
            gp, pHp = g @ p, p @ (H @ p)
            for alpha in BACKTRACK:
                Ea = problem.evaluate(u + alpha * p, 0)[0]
                pa = -(alpha * gp + 0.5 * alpha * alpha * pHp)
                if np.isfinite(Ea) and pa > 0 and (E - Ea) / pa > 0.25:
                    p, pn = alpha * p, alpha * pn
                    rho, hits = (E - Ea) / pa, False
                    break
        if rho < 0.25:  # eq. (4.4) ratio test
            radius = 0.25 * pn
        elif rho > 0.75 and hits:
            radius = min(2.0 * radius, max_radius)
        nit += 1
        if rho > eta:
            u = u + p
            E, g, H = problem.evaluate(u, 2)
            gn = np.max(np.abs(g))
            rejected = 0
        else:
            rejected += 1
        rec.row(E, gn, radius, lam, rho=rho, **step)
        if rejected >= 30 or radius <= 1e-15 * (problem.scale + np.linalg.norm(u)):
            status = 2
        elif rec.stop_requested(u, E, gn, nit):
            status = 3
    return rec.result(u, E, gn, nit, status)


def _nsolve(subproblem):
    """Linear solves (or preconditioner applications) of the subproblem's factor so far."""
    return int(getattr(getattr(subproblem, "factor", None), "nsolve", 0))


def _check_finite(E, g, where):
    if not np.isfinite(E) or not np.all(np.isfinite(g)):
        raise ValueError(f"non-finite energy or gradient at {where} (E = {E})")
