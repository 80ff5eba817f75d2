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

At the same cost, the extrapolated steps end in the minimum of a tight reference
integration at least as often as first-order ones (``extrapolate=False``): 9 / 10 against
8 / 10 random 8 x 8 sheets at ``tol = 1e-3``, 10 / 10 against 9 / 10 at 1e-4
(benchmarks/FIDELITY.md, "First-order steps against the extrapolated ones", 2026-12-22).

The default ``tol = 1e-5`` comes from ``springfem bench fidelity`` (benchmarks/FIDELITY.md,
run on 2026-12-17):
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

import numpy as np

from springfem.solvers.lagged import ShiftedPCG
from springfem.solvers.linalg import NotPositiveDefinite
from springfem.solvers.newton import (
    MAX_SADDLE_KICKS,
    SHIFT_FLOOR,
    negative_curvature,
    newton,
    stop_status,
)
from springfem.solvers.record import Recorder
from springfem.solvers.result import History

#: Size of the kick off a saddle, rms per node in units of the lattice spacing (that of the
#: seeded noise of a flat start).
KICK = 1e-3

#: Below this many unknowns ``steps="auto"`` factorises every step system: a factorisation
#: of so small a matrix costs less than the PCG iterations that would replace it (random
#: sheets with edge springs and paper bending from flat, direct over PCG time: 0.83 at 192
#: unknowns, 0.99 at 432, 1.37 at 1200; benchmarks/RELAX.md, "Two defaults of the solvers",
#: measured 2026-12-22 with ``springfem bench flow-steps``).
PCG_MIN_UNKNOWNS = 1000

#: How the step systems may be solved (option ``steps`` of :func:`flow`).
STEPS = ("auto", "pcg", "direct")

__all__ = ["flow", "StepDoubling", "saddle_kick", "PCG_MIN_UNKNOWNS", "STEPS"]


def flow(problem, u0, factor, subproblem, *, gtol_abs=1e-10, maxiter=1000, tol=1e-5, rtol=0.0,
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
    gtol_abs : float
        Gradient max-norm for convergence (absolute: energy / length).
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
    if steps not in STEPS:
        raise ValueError(f"steps must be one of {STEPS}, got {steps!r}")
    if steps == "auto":
        steps = "direct" if problem.n < PCG_MIN_UNKNOWNS else "pcg"
    lagged = None
    if steps == "pcg" and getattr(factor, "name", "") != "krylov":
        # its own factor object: the basin test and the final Newton factorise the other
        lagged = ShiftedPCG(copy.copy(factor))

    def counts():
        extra_f, extra_s = (0, 0) if lagged is None else (lagged.nfactor, lagged.nsolve)
        return factor.nfactor + extra_f, getattr(factor, "nsolve", 0) + extra_s

    rec = Recorder(problem, "flow", backend, gtol_abs, callback, counts=counts)
    stepper = StepDoubling(factor if lagged is None else lagged, tol * problem.scale, rtol,
                           extrapolate)
    u = np.array(u0, dtype=float)
    check_basin = True
    E, g, H = problem.evaluate(u, 2)
    if not np.isfinite(E) or not np.all(np.isfinite(g)):
        raise ValueError(f"non-finite energy or gradient at the start (E = {E})")
    scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
    dt = 0.1 / scale if dt is None else float(dt)
    gn = np.max(np.abs(g), initial=0.0)
    rec.start(E, gn, np.nan, 1.0 / dt)
    nit = nflow = 0
    t_phys = 0.0
    status, kicks = None, 0
    while status is None:
        status = stop_status(gn, gtol_abs, nit, maxiter)
        if status == 0:
            # Stationary: a minimum, or a saddle the flow cannot leave by itself (an exactly
            # flat frustrated sheet), which gets a kick and the flow goes on.
            kick = saddle_kick(problem, H, subproblem, gtol_abs)
            if kick is not None:
                if kicks >= MAX_SADDLE_KICKS:
                    status = 5
                    break
                kicks += 1
                u = u + kick
                E, g, H = problem.evaluate(u, 2)
                gn = np.max(np.abs(g))
                check_basin, status = True, None
                continue
        if status is not None:
            break
        if check_basin and _in_basin(factor, H, g, scale, basin * problem.scale, lagged):
            break
        nit += 1
        step = stepper.propose(problem, u, g, H, dt)
        if step is None:  # H + I/dt not positive definite: a shorter step
            dt *= 0.25
            rec.row(E, gn, np.nan, 1.0 / dt)
            continue
        dx, err, allowed = step
        if err <= allowed:
            u = u + dx
            E, g, H = problem.evaluate(u, 2)
            gn = np.max(np.abs(g))
            t_phys += dt
            nflow += 1
            check_basin = err < 0.25 * allowed
        dt = stepper.next_dt(dt, err, allowed)
        rec.row(E, gn, np.nan, 1.0 / dt)
        if rec.stop_requested(u, E, gn, nit):
            status = 3
    if status is None:  # in the basin: Newton to the end
        return _newton_to_the_end(problem, u, subproblem, rec, nit, maxiter, radius,
                                  max_radius, counts, nflow=nflow, flow_time=t_phys)
    return rec.result(u, E, gn, nit, status, nflow=nflow, flow_time=t_phys)


class StepDoubling:
    """Linearly implicit Euler steps of the flow with step-doubling error control.

    Parameters
    ----------
    solver : object
        A factor (``factor(H, shift)``, ``solve(b)``) or a
        :class:`springfem.solvers.lagged.ShiftedPCG` (``prepare(H, shift)``, ``solve(b)``).
    atol : float
        Local error allowed per step (units of length).
    rtol : float
        Relative part of the allowed error, times the step's max-norm.
    extrapolate : bool
        Take the Richardson extrapolation of the two half steps and the full step.
    """

    def __init__(self, solver, atol, rtol, extrapolate):
        self.solver, self.atol, self.rtol, self.extrapolate = solver, atol, rtol, extrapolate

    def propose(self, problem, u, g, H, dt):
        """``(dx, err, allowed)`` of a step of ``dt`` from ``u``, or None where H + I/dt is
        not positive definite. ``dx`` is the state change to take if ``err <= allowed``."""
        try:
            dx1 = _step(self.solver, H, g, dt)
            dxa = _step(self.solver, H, g, 0.5 * dt)  # first half step
            ga = problem.evaluate(u + dxa, 1)[1]
            dxb = self.solver.solve(-ga)  # second half step, Hessian frozen at the start
        except NotPositiveDefinite:
            return None
        dx = dxa + dxb
        err = float(np.max(np.abs(dx - dx1)))
        allowed = self.rtol * float(np.max(np.abs(dx))) + self.atol
        if self.extrapolate and err <= allowed:
            dx = 2.0 * dx - dx1  # Richardson: second order
        return dx, err, allowed

    @staticmethod
    def next_dt(dt, err, allowed):
        """The next time step: grown as sqrt(allowed / err) (at most 4x) after an accepted
        step, never shrunk; cut (at most 5x) after a rejected one."""
        if err <= allowed:
            grow = 4.0 if err == 0 else min(4.0, 0.9 * np.sqrt(allowed / err))
            return dt * max(grow, 1.0)
        return dt * max(0.2, 0.9 * np.sqrt(allowed / err))


def saddle_kick(problem, H, subproblem, gtol_abs):
    """The kick off a saddle at a stationary state, or None at a minimum.

    Along the negative-curvature direction (:func:`springfem.solvers.newton.negative_curvature`),
    of rms :data:`KICK` lattice spacings per node, as the seeded noise of a flat start.
    """
    v = negative_curvature(H, subproblem, gtol_abs / problem.scale)
    if v is None:
        return None
    return KICK * problem.scale * np.sqrt(max(problem.n, 3) / 3) * v


def _newton_to_the_end(problem, u, subproblem, rec, nit, maxiter, radius, max_radius, counts,
                       **extra):
    """Trust-region Newton from a state inside a minimum's basin; the run's one result."""
    res = newton(problem, u, subproblem, gtol_abs=rec.gtol_abs, maxiter=maxiter - nit,
                 method="flow", backend=rec.backend, callback=rec.callback, radius=radius,
                 max_radius=max_radius)
    offset = rec.history["time"][-1]
    for row in zip(*(res.history[c] for c in History.columns)):
        rec.history.append(row[0] + offset, *row[1:])
    nfactor, nsolve = counts()
    res.update(nit=nit + res.nit, history=rec.history, nfactor=nfactor, nsolve=nsolve, **extra)
    return res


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
