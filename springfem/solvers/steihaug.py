"""The trust-region subproblem by preconditioned Steihaug-Toint truncated CG.

:class:`SteihaugSubproblem` solves ``min_p g.p + p.H p / 2`` subject to ``|p| <= radius``
for :func:`springfem.solvers.newton.newton`, preconditioned by a factor object with the interface
of :class:`springfem.solvers.linalg.CholmodFactor` (in practice the AMG hierarchy of
:class:`springfem.solvers.krylov.KrylovFactor`, which re-exports this class), built on
``H + sigma I`` with ``sigma >= 0`` large enough for a positive definite preconditioner.
"""

from __future__ import annotations

import numpy as np

from springfem.solvers.linalg import (
    NotPositiveDefinite,
    block_diagonal,
    min_block_eigenvalue,
    node_blocksize,
)

__all__ = ["SteihaugSubproblem", "FORCING"]

#: Named forcing terms of :class:`SteihaugSubproblem`: eta(|g|) in ``|r| <= eta |g|``.
FORCING = {
    "superlinear": lambda gn: min(0.5, np.sqrt(gn)),
    "quadratic": lambda gn: min(0.5, gn),
}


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
    last_exit : str
        How the last call ended (a name of :attr:`springfem.solvers.result.History.EXITS`).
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
        self.last_exit = None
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
            self.last_iterations, self.last_exit = 0, "interior"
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
                self.last_exit = "boundary" if hits else "interior"
        return p, hits, float(sigma)

    def _first_shift(self, H, scale):
        """Round-off floor, raised above the diagonal blocks' and the previous call's needs."""
        sigma = 1e-12 * scale
        lam = min_block_eigenvalue(block_diagonal(H, node_blocksize(H.shape[0])))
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
                self.last_exit = "negative curvature"
                return p + _best_boundary_step(p, d, r, dHd, radius) * d, True
            alpha = rz / dHd
            p_next = p + alpha * d
            if np.linalg.norm(p_next) >= radius:  # leaves the region: stop on the boundary
                self.last_exit = "boundary"
                return p + _boundary_step(p, d, radius) * d, True
            p = p_next
            r = r + alpha * Hd
            if np.linalg.norm(r) <= tol:
                self.last_iterations, self.last_exit = k + 1, "interior"
                return p, False
            z = M(r)
            rz_new = float(r @ z)
            d = -z + (rz_new / rz) * d
            rz = rz_new
        self.last_iterations, self.last_exit = maxiter, "iteration cap"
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
