"""Overdamped gradient flow dx/dt = -grad E, integrated implicitly, ending with Newton.

Each linearly implicit Euler step solves ``(H + I/dt) dx = -g`` with the same sparse
factorisation machinery as Newton. The step size is adapted by step doubling: one step of
dt is compared with two steps of dt/2 (the second half step reuses the Hessian of the
start, so a step costs two factorisations); their max-norm difference estimates the local
error of the first-order method and is held below ``tol`` lattice spacings. The state taken
is the Richardson extrapolation of the two (second order), and dt grows as sqrt(tol / err),
at most 4x per step, as the flow settles. ``H + I/dt`` must be positive definite (dt below
1/|lowest eigenvalue| on a saddle): if the factorisation says otherwise dt is cut. Once the
Hessian itself is positive definite and the Newton step is shorter than ``basin``, the state
is inside the minimum's basin and trust-region Newton finishes the job.

Measured on a random 8 x 8 sheet with edge springs and paper bending from flat plus 1e-3
noise: first-order steps (``extrapolate=False``) ended in a different minimum from a fine
explicit (RK45) integration at every tolerance tried (1e-2 ... 1e-4).

The default ``tol = 1e-5`` comes from ``springfem bench fidelity`` (benchmarks/FIDELITY.md):
ensembles of 30 relaxations, each also integrated by scipy's BDF at rtol 1e-8. With paper
bending, random 8 x 8 sheets started flat end in the reference's minimum in 28 / 30 runs at
``tol = 1e-3``, 29 / 30 at 1e-4 and 30 / 30 at 1e-5 (the others in other minima, 0.1 to
0.2 a away); the puckered 7 x 7 sheet in 29 / 30 at 1e-3 and 30 / 30 at 1e-4; shaped starts
(cylinder placement, edge springs) in 30 / 30 from 1e-3. 1e-5 is the loosest tolerance at
which every realisation of those ensembles ends in the reference's minimum; it costs about
7 times the factorisations of 1e-3 there. A sheet with a continuum of zero-energy states
(random, no bending and no edge springs) has no isolated minimum: its end point moves along
the valley with the integration error, up to about 7 ``tol`` (0.058 a at 1e-3, 7e-5 a at
1e-5), and all 30 realisations of that ensemble end within 1e-6 a of the reference only at
``tol = 1e-7`` (ten times the cost of 1e-5): pass it when that end point itself matters.
"""

from __future__ import annotations

import copy
import time

import numpy as np

from springfem.solvers.linalg import NotPositiveDefinite
from springfem.solvers.newton import (
    MAX_SADDLE_KICKS,
    SHIFT_FLOOR,
    negative_curvature,
    newton,
    stop_status,
)
from springfem.solvers.result import History, RelaxResult

#: Size of the kick off a saddle, rms per node in units of the lattice spacing (that of the
#: seeded noise of a flat start).
KICK = 1e-3

#: Below this many unknowns ``steps="auto"`` factorises every step system: a factorisation
#: of so small a matrix costs less than the PCG iterations that would replace it (random
#: sheets with edge springs and paper bending from flat: direct/PCG time 0.42 at 192
#: unknowns, 0.89 at 432, 1.16 at 1200).
PCG_MIN_UNKNOWNS = 1000

#: How the step systems may be solved (option ``steps`` of :func:`flow`).
STEPS = ("auto", "pcg", "direct")

__all__ = ["flow", "PCG_MIN_UNKNOWNS", "STEPS"]


def flow(problem, u0, factor, subproblem, *, gtol=1e-10, maxiter=1000, tol=1e-5, rtol=0.0,
         basin=1e-2, dt=None, extrapolate=True, callback=None, backend="", radius=None,
         max_radius=None, steps="auto"):
    """Follow the gradient flow from ``u0`` to a minimum.

    Parameters
    ----------
    problem : springfem.energy.problem.Problem
    u0 : ndarray, shape (n,)
    factor : object with ``factor(H, shift)`` (raises NotPositiveDefinite) and ``solve(b)``
        The linear solver for ``H + I/dt``.
    subproblem : object
        Trust-region subproblem for the final Newton phase (shares ``factor``).
    gtol : float
        Gradient max-norm for convergence (units of k a).
    maxiter : int
        Maximum number of flow steps plus Newton iterations.
    tol, rtol : float
        Local error allowed per step (default ``tol = 1e-5``, see the module docstring):
        ``tol`` lattice spacings plus ``rtol`` times the step's
        max-norm. The error estimate is the max-norm difference between one step of dt and
        two of dt/2; the state taken is their Richardson extrapolation (second order).
    extrapolate : bool
        Take the Richardson-extrapolated state (default) rather than the two half steps.
    basin : float
        Hand over to Newton once H is positive definite and the Newton step is shorter than
        ``basin`` lattice spacings (max-norm).
    radius, max_radius : float, optional
        Trust radii of the final Newton phase (see :func:`springfem.solvers.newton.newton`).
    dt : float, optional
        First time step (units of 1/k with unit mobility). Default ``0.1 / max|diag H|``.
    steps : {"auto", "pcg", "direct"}
        How the steps' systems ``(H + I/dt) dx = -g`` are solved: ``auto`` (default):
        ``direct`` below :data:`PCG_MIN_UNKNOWNS` unknowns, ``pcg`` above; ``pcg``:
        preconditioned CG to relative residual 1e-10 with the lagged factor of an earlier
        ``H + I/dt`` (:class:`springfem.solvers.lagged.ShiftedPCG`, refactorised when dt moved by
        more than 4x or CG needed more than 20 iterations), and a rough PCG Newton
        step gating the basin test's factorisation; ``direct``: a factorisation per system.
        The Krylov backend always takes its own AMG-preconditioned solves.

    Returns
    -------
    RelaxResult
        With ``nflow`` (accepted flow steps) and ``flow_time`` (physical time followed).
    """
    t0 = time.perf_counter()
    if steps not in STEPS:
        raise ValueError(f"steps must be one of {STEPS}, got {steps!r}")
    if steps == "auto":
        steps = "direct" if problem.n < PCG_MIN_UNKNOWNS else "pcg"
    lagged = None
    if steps == "pcg" and getattr(factor, "name", "") != "krylov":
        from springfem.solvers.lagged import ShiftedPCG

        # its own factor object: the basin test and the final Newton factorise the other
        lagged = ShiftedPCG(copy.copy(factor))
    u = np.array(u0, dtype=float)
    atol_abs = tol * problem.scale
    check_basin = True
    E, g, H = problem.evaluate(u, 2)
    if not np.isfinite(E) or not np.all(np.isfinite(g)):
        raise ValueError(f"non-finite energy or gradient at the start (E = {E})")
    scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
    dt = 0.1 / scale if dt is None else float(dt)
    hist = History()
    gn = np.max(np.abs(g), initial=0.0)
    hist.append(0.0, E, gn, np.nan, 1.0 / dt)
    nit = nflow = 0
    t_phys = 0.0
    status, kicks = None, 0
    while status is None:
        status = stop_status(gn, gtol, nit, maxiter)
        if status == 0:
            # Stationary: a minimum, or a saddle the flow cannot leave by itself (an exactly
            # flat frustrated sheet). A saddle gets a kick of rms KICK a per node along its
            # negative-curvature direction, as noise would give it, and the flow goes on.
            v = negative_curvature(H, subproblem, gtol / problem.scale)
            if v is not None:
                if kicks >= MAX_SADDLE_KICKS:
                    status = 5
                    break
                kicks += 1
                u = u + KICK * problem.scale * np.sqrt(max(problem.n, 3) / 3) * v
                E, g, H = problem.evaluate(u, 2)
                gn = np.max(np.abs(g))
                check_basin, status = True, None
                continue
        if status is not None:
            break
        if check_basin and _in_basin(factor, H, g, scale, basin * problem.scale, lagged):
            break
        nit += 1
        solver = factor if lagged is None else lagged
        try:
            dx1 = _step(solver, H, g, dt)
            dxa = _step(solver, H, g, 0.5 * dt)  # first half step
            ga = problem.evaluate(u + dxa, 1)[1]
            dxb = solver.solve(-ga)  # second half step, Hessian frozen at the start
        except NotPositiveDefinite:
            dt *= 0.25
            hist.append(time.perf_counter() - t0, E, gn, np.nan, 1.0 / dt)
            continue
        dx = dxa + dxb
        err = float(np.max(np.abs(dx - dx1)))
        allowed = rtol * float(np.max(np.abs(dx))) + atol_abs
        if err <= allowed:
            if extrapolate:
                dx = 2.0 * dx - dx1  # Richardson: second order
            u = u + dx
            E, g, H = problem.evaluate(u, 2)
            gn = np.max(np.abs(g))
            t_phys += dt
            nflow += 1
            grow = 4.0 if err == 0 else min(4.0, 0.9 * np.sqrt(allowed / err))
            dt *= max(grow, 1.0)
            check_basin = err < 0.25 * allowed
        else:
            dt *= max(0.2, 0.9 * np.sqrt(allowed / err))
        hist.append(time.perf_counter() - t0, E, gn, np.nan, 1.0 / dt)
        if callback is not None and callback(RelaxResult(x=problem.full(u), energy=E,
                                                         grad_norm=gn, nit=nit)):
            status = 3
    extra_f = 0 if lagged is None else lagged.nfactor
    extra_s = 0 if lagged is None else lagged.nsolve
    if status is None:  # in the basin: Newton to the end
        res = newton(problem, u, subproblem, gtol=gtol, maxiter=maxiter - nit, method="flow",
                     backend=backend, callback=callback, radius=radius, max_radius=max_radius)
        offset = hist["time"][-1]
        for row in zip(*(res.history[c] for c in History.columns)):
            hist.append(row[0] + offset, *row[1:])
        res.update(nit=nit + res.nit, history=hist, nflow=nflow, flow_time=t_phys,
                   nfactor=subproblem.nfactor + extra_f, nsolve=res.nsolve + extra_s)
        return res
    return RelaxResult(x=problem.full(u), u=u, energy=float(E), grad_norm=float(gn), nit=nit,
                       nfactor=factor.nfactor + extra_f,
                       nsolve=getattr(factor, "nsolve", 0) + extra_s, converged=status == 0,
                       status=status, success=status == 0,
                       message=RelaxResult.STATUS_MESSAGES[status], method="flow",
                       backend=backend, history=hist, nflow=nflow, flow_time=t_phys)


def _step(solver, H, g, dt):
    """Linearly implicit Euler step: solve (H + I/dt) dx = -g (a factor, or ShiftedPCG)."""
    if hasattr(solver, "prepare"):
        solver.prepare(H, 1.0 / dt)
    else:
        solver.factor(H, 1.0 / dt)
    return solver.solve(-g)


def _in_basin(factor, H, g, scale, tol_abs, lagged=None):
    """True when H is positive definite and the Newton step is shorter than ``tol_abs``.

    With ``lagged`` (:class:`springfem.solvers.lagged.ShiftedPCG`), a rough PCG Newton step decides
    first: non-positive curvature, or a step longer than twice ``tol_abs``, means outside
    without a factorisation.
    """
    if lagged is not None:
        try:
            est = lagged.newton_step_estimate(H, g)
        except NotPositiveDefinite:
            return False
        if est is not None and float(np.max(np.abs(est))) > 2.0 * tol_abs:
            return False
    try:
        factor.factor(H, SHIFT_FLOOR * scale)
        step = factor.solve(-g)  # an iterative backend may find indefiniteness only here
    except NotPositiveDefinite:
        return False
    return float(np.max(np.abs(step))) <= tol_abs
