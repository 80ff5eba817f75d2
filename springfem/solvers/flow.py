"""Overdamped gradient flow dx/dt = -grad E, integrated implicitly, ending with Newton.

The default integrator (``scheme="rodas4"``) is RODAS4 (:mod:`springfem.solvers.rosenbrock`),
the L-stable Rosenbrock method of order 4: each step factorises ``H + I/(gamma dt)`` once
with the same sparse machinery as Newton (``gamma = 1/4``) and solves six systems with it;
its embedded order-3 solution estimates the local error, held below ``tol`` lattice
spacings (max-norm), and the step follows as ``(tol / err)^(1/4)`` with Gustafsson's
predictive control. ``H + I/(gamma dt)`` must be positive definite (on a saddle, dt below
``1 / (gamma |lowest eigenvalue|)``): where the factorisation says otherwise dt is cut.
``scheme="rodas3"`` is its four-stage order-3 sibling (``gamma = 1/2``, embedded order 2,
Sandu et al. 1997), whose second stage sits at the step's own state: two new gradients a
step instead of five, for more steps (benchmarks/FIDELITY.md, "RODAS3 beside RODAS4").
``scheme="euler"`` keeps the earlier integrator for comparison: linearly implicit Euler
steps ``(H + I/dt) dx = -g`` with step-doubling error control (two factorisations a step,
first order, Richardson-extrapolated to second; dt grows as ``sqrt(tol / err)``).

Once the Hessian itself is positive definite and the Newton step is shorter than ``basin``,
the state is inside the minimum's basin and trust-region Newton finishes the job. The
Rosenbrock flow's steps grow without bound as it settles and it usually converges by itself
first, so its basin tests back off (:data:`BASIN_GAP_MAX`).

Each scheme's default ``tol`` (:data:`SCHEMES`) is the loosest at which every realisation of
every ensemble of ``springfem bench fidelity`` with isolated minima ends in the minimum of a
tight reference integration (scipy's BDF at rtol 1e-8): benchmarks/FIDELITY.md has the
tables. A sheet with a continuum of zero-energy states (random, no bending and no edge
springs) has no isolated minimum: its end point moves along the valley with the
integration error, in proportion to ``tol``; pass a tighter ``tol`` when that end point
itself matters.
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
from springfem.solvers.record import Recorder, counted
from springfem.solvers.result import History
from springfem.solvers.rosenbrock import TABLEAUS, Rosenbrock, prepare

#: Size of the kick off a saddle, rms per node in units of the lattice spacing (that of the
#: seeded noise of a flat start).
KICK = 1e-3

#: Below this many unknowns ``steps="auto"`` factorises every step system: a factorisation
#: of so small a matrix costs less than the PCG iterations that would replace it (random
#: sheets with edge springs and paper bending from flat, direct over PCG time: 0.83 at 192
#: unknowns, 0.99 at 432, 1.37 at 1200; benchmarks/RELAX.md, "Two defaults of the solvers",
#: measured 2026-12-22 with ``springfem bench flow-steps``).
PCG_MIN_UNKNOWNS = 1000

#: Integration schemes of :func:`flow` (option ``scheme``) and the default ``tol`` of each.
SCHEMES = {"rodas4": 1e-3, "rodas3": 1e-4, "euler": 1e-5}

#: Most accepted steps between two basin tests of ``scheme="rodas4"``: after a test that
#: finds the state outside the minimum's basin the next waits 1, 2, 4, ... steps. The
#: Rosenbrock flow's steps grow without bound as it settles, so it usually converges by
#: itself before a test succeeds, and each test costs a factorisation.
BASIN_GAP_MAX = 32

#: How the step systems may be solved (option ``steps`` of :func:`flow`).
STEPS = ("auto", "pcg", "direct")

__all__ = ["flow", "StepDoubling", "saddle_kick", "PCG_MIN_UNKNOWNS", "SCHEMES", "STEPS"]


def flow(problem, u0, factor, subproblem, *, gtol_abs=1e-10, maxiter=1000, scheme="rodas4",
         tol=None, rtol=0.0, basin=1e-2, dt=None, extrapolate=True, callback=None, backend="",
         radius=None, max_radius=None, steps="auto"):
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
    scheme : {"rodas4", "rodas3", "euler"}
        The integrator (module docstring).
    tol, rtol : float
        Local error allowed per step: ``tol`` lattice spacings (default: the scheme's, in
        :data:`SCHEMES`) plus ``rtol`` times the step's max-norm. The error estimate is the
        max-norm of the embedded solution's difference (``rodas4``, ``rodas3``), or of the
        difference between one step of dt and two of dt/2 (``euler``).
    extrapolate : bool
        ``euler`` only: take the Richardson-extrapolated state (default) rather than the two
        half steps.
    basin : float
        Hand over to Newton once H is positive definite and the Newton step is shorter than
        ``basin`` lattice spacings (max-norm).
    radius, max_radius : float, optional
        Trust radii of the final Newton phase (see :func:`springfem.solvers.newton.newton`).
    dt : float, optional
        First time step (units of 1/k with unit mobility). Default ``0.1 / max|diag H|``.
    steps : {"auto", "pcg", "direct"}
        How the steps' systems are solved: ``auto`` (default): ``direct`` for ``rodas4``
        (its six solves a step share one factorisation, which then costs less than PCG
        with a lagged factor at every size measured), and for ``euler`` below
        :data:`PCG_MIN_UNKNOWNS` unknowns, ``pcg`` above; ``pcg``: preconditioned CG to
        relative residual 1e-10 with the lagged factor of an earlier step matrix
        (:class:`springfem.solvers.lagged.ShiftedPCG`, refactorised when its shift moved by
        more than 4x or CG needed more than 20 iterations), and a rough PCG Newton step
        gating the basin test's factorisation; ``direct``: a factorisation per step matrix.
        The Krylov backend always takes its own AMG-preconditioned solves.

    Returns
    -------
    RelaxResult
        With ``nflow`` (accepted flow steps), ``nreject`` (rejected ones) and
        ``flow_time`` (physical time followed).
    """
    if steps not in STEPS:
        raise ValueError(f"steps must be one of {STEPS}, got {steps!r}")
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {tuple(SCHEMES)}, got {scheme!r}")
    tol = SCHEMES[scheme] if tol is None else tol
    if steps == "auto":
        steps = "direct" if scheme != "euler" or problem.n < PCG_MIN_UNKNOWNS else "pcg"
    lagged = None
    if steps == "pcg" and getattr(factor, "name", "") != "krylov":
        # its own factor object: the basin test and the final Newton factorise the other
        lagged = ShiftedPCG(copy.copy(factor))

    def counts():
        extra_f, extra_s = (0, 0) if lagged is None else (lagged.nfactor, lagged.nsolve)
        return factor.nfactor + extra_f, getattr(factor, "nsolve", 0) + extra_s

    problem = counted(problem)  # its Newton phase adds to the same counts
    rec = Recorder(problem, "flow", backend, gtol_abs, callback, counts=counts)
    solver = factor if lagged is None else lagged
    if scheme == "euler":
        stepper = StepDoubling(solver, tol * problem.scale, rtol, extrapolate)
    else:
        stepper = Rosenbrock(solver, tol * problem.scale, rtol, TABLEAUS[scheme])
    u = np.array(u0, dtype=float)
    check_basin = True
    E, g, H = problem.evaluate(u, 2)
    if not np.isfinite(E) or not np.all(np.isfinite(g)):
        raise ValueError(f"non-finite energy or gradient at the start (E = {E})")
    scale = float(np.max(np.abs(H.diagonal()), initial=0.0)) or 1.0
    dt = 0.1 / scale if dt is None else float(dt)
    gn = np.max(np.abs(g), initial=0.0)
    rec.start(E, gn, np.nan, 1.0 / dt)
    nit = nflow = nreject = 0
    t_phys = 0.0
    status, kicks, wait, gap = None, 0, 0, 1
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
                check_basin, status, wait, gap = True, None, 0, 1
                continue
        if status is not None:
            break
        if check_basin and wait <= 0:
            if _in_basin(factor, H, g, scale, basin * problem.scale, lagged):
                break
            if scheme != "euler":  # the next test after 1, 2, 4, ... accepted steps
                wait, gap = gap, min(2 * gap, BASIN_GAP_MAX)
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
            wait -= 1
            check_basin = err < 0.25 * allowed
        else:
            nreject += 1
        dt = stepper.next_dt(dt, err, allowed)
        rec.row(E, gn, np.nan, 1.0 / dt)
        if rec.stop_requested(u, E, gn, nit):
            status = 3
    if status is None:  # in the basin: Newton to the end
        return _newton_to_the_end(problem, u, subproblem, rec, nit, maxiter, radius,
                                  max_radius, counts, nflow=nflow, nreject=nreject,
                                  flow_time=t_phys)
    return rec.result(u, E, gn, nit, status, nflow=nflow, nreject=nreject, flow_time=t_phys)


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
        """``(dx, err, allowed)`` of a step of ``dt`` from ``u`` (gradient ``g``, Hessian
        ``H``), or None where H + I/dt is not positive definite. ``dx`` is the state change
        to take if ``err <= allowed``."""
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
    prepare(solver, H, 1.0 / dt)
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
