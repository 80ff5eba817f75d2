"""L-BFGS preconditioned by a lagged sparse factor (method ``plbfgs``).

L-BFGS (Nocedal & Wright, *Numerical Optimization*, 2nd ed., algorithm 7.4) whose initial
inverse Hessian is ``M^{-1}``, the solve with the factor of an earlier shifted Hessian
(:class:`springfem.solvers.lagged.LaggedPreconditioner`), as in the preconditioned L-BFGS of
Packwood et al., "A universal preconditioner for simulating condensed phase materials",
J. Chem. Phys. 144, 164109 (2016) (ASE's ``PreconLBFGS``), with the exact Hessian of the
model in place of their pair-potential preconditioner. Between refreshes only energies and
gradients are evaluated; the Hessian is assembled and factorised every ``refactor_every``
iterations, or sooner when the quasi-Newton direction is not a descent direction.

Each iteration takes the two-loop direction, caps its largest coordinate at ``maxstep``
and backtracks (quadratic interpolation, Armijo condition ``c1 = 1e-4``); a curvature pair
is kept only when ``y.s > 0``.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from springfem.solvers.lagged import LaggedPreconditioner
from springfem.solvers.record import GradientRun, Halt, NonFinite, Recorder, counted, maxnorm

__all__ = ["plbfgs"]

#: Armijo constant of the backtracking line search.
C1 = 1e-4
#: Trial points per line search before the run stops (status 2).
MAX_BACKTRACK = 30


def plbfgs(problem, u0, factor, *, gtol_abs=1e-10, maxiter=100_000, callback=None, maxcor=20,
           refactor_every=15, maxstep=0.2, backend=""):
    """Minimise with L-BFGS preconditioned by a lagged factorisation of the Hessian.

    Parameters
    ----------
    problem : springfem.energy.problem.Problem
        ``evaluate(u, order)``, ``full(u)``, ``n`` and ``scale`` (typical length a).
    u0 : ndarray, shape (n,)
    factor : springfem.solvers.linalg.CholmodFactor, ScipyFactor or
    springfem.solvers.krylov.KrylovFactor
        Factorises the shifted Hessian for the preconditioner.
    gtol_abs : float
        Converged when the gradient max-norm is <= gtol_abs (absolute: energy / length).
    maxiter : int
        Maximum iterations.
    callback : callable, optional
        ``callback(intermediate_result)`` after every iteration; a true return value or
        StopIteration stops the run (status 3).
    maxcor : int
        Correction pairs kept.
    refactor_every : int
        Iterations between refactorisations of the preconditioner.
    maxstep : float
        Largest coordinate change of a trial step, in units of the lattice spacing.
    backend : str
        Recorded in the result.

    Returns
    -------
    RelaxResult
        With ``nfactor`` (factorisations, failed rungs of the shift ladder included),
        ``nsolve`` (preconditioner applications), ``nfev``, ``njev`` and ``nhev`` (energy,
        gradient and Hessian evaluations) and ``nhess`` (Hessian assemblies, equal to
        ``nhev``).
    """
    pre = LaggedPreconditioner(factor)
    problem = counted(problem)
    run = GradientRun(problem, u0, Recorder(problem, "plbfgs", backend, gtol_abs, callback,
                                            counts=lambda: (pre.nfactor, pre.nsolve)))
    S, Y = deque(maxlen=int(maxcor)), deque(maxlen=int(maxcor))
    cap = float(maxstep) * problem.scale
    since, nhess = None, 0
    status, detail = 0, ""
    try:
        while maxnorm(run.g) > gtol_abs:
            if run.nit >= maxiter:
                status = 1
                break
            if since is None or since >= refactor_every or not pre.valid():
                pre.refresh(problem.evaluate(run.u, 2)[2])
                nhess += 1
                since = 0
            g = run.g
            d = -_two_loop(g, S, Y, pre.apply)
            gd = float(g @ d)
            if not gd < 0:  # the memory misleads: restart from the preconditioned gradient
                S.clear()
                Y.clear()
                d = -pre.apply(g)
                gd = float(g @ d)
            out = _line_search(run, d, gd, cap)
            if out is None:
                if S or since:  # once more from a fresh factor and an empty memory
                    S.clear()
                    Y.clear()
                    since = None
                    continue
                status, detail = 2, "the line search found no decrease"
                break
            s, E1, g1 = out
            y = g1 - g
            if float(y @ s) > 0:
                S.append(s)
                Y.append(y)
            run.accept(run.u + s, E1, g1)
            since += 1
    except Halt:
        status = 3
    except NonFinite as err:
        status, detail = 4, f"{err} at iteration {run.nit + 1}"
    res = run.result(status, detail)
    res.update(nhess=nhess)
    return res


def _two_loop(g, S, Y, h0):
    """``H_k g`` by the L-BFGS two-loop recursion with initial inverse Hessian ``h0``."""
    q = g.copy()
    alphas = []
    for s, y in zip(reversed(S), reversed(Y)):
        a = float(s @ q) / float(y @ s)
        q -= a * y
        alphas.append(a)
    r = h0(q)
    for (s, y), a in zip(zip(S, Y), reversed(alphas)):
        b = float(y @ r) / float(y @ s)
        r += (a - b) * s
    return r


def _line_search(run, d, gd, cap):
    """Backtracking along ``d`` from the run's state; ``(s, E, g)`` or None."""
    E0, gn0 = run.E, maxnorm(run.g)
    dmax = float(np.max(np.abs(d)))
    alpha = min(1.0, cap / dmax) if dmax > 0 else 1.0
    roundoff = 1e3 * np.finfo(float).eps * max(abs(E0), 1e-300)
    for _ in range(MAX_BACKTRACK):
        try:
            E1, g1 = run.evaluate(run.u + alpha * d)
        except NonFinite:
            alpha *= 0.25
            continue
        if E1 <= E0 + C1 * alpha * gd:
            return alpha * d, E1, g1
        if abs(E1 - E0) <= roundoff and maxnorm(g1) < gn0:
            return alpha * d, E1, g1  # energy change lost in round-off: judge by the gradient
        # minimiser of the quadratic through E0, gd and E1, kept in [0.1, 0.5] alpha
        denom = 2.0 * (E1 - E0 - gd * alpha)
        new = -gd * alpha * alpha / denom if denom > 0 else 0.5 * alpha
        alpha = min(max(new, 0.1 * alpha), 0.5 * alpha)
    return None
