"""Baseline minimisers for comparison with the Newton solver: L-BFGS and FIRE.

Both work on a *problem* in reduced coordinates, the object the solver layer builds:

- ``problem.n`` : number of unknowns;
- ``problem.evaluate(u, order)`` : ``u`` (n,) -> ``(E, g, H)``, where ``g`` is ``None``
  for ``order=0`` and ``H`` (sparse, (n, n)) is ``None`` for ``order < 2``;
- ``problem.full(u)`` : ``u`` (n,) -> (N, 3) positions of all nodes.

They return a :class:`~springfem.solvers.result.RelaxResult` like :func:`springfem.relax`, with
``nfactor = 0``, ``backend = "none"`` and the reduced unknowns in ``u``. The history has
``nit + 1`` rows: row 0 is the starting point, row ``k`` the state after iteration ``k``;
``radius`` and ``shift`` are NaN.

Examples
--------
>>> import numpy as np
>>> from springfem.solvers.baselines import fire, lbfgs
>>> class Bowl:
...     n = 2
...     def evaluate(self, u, order):
...         return 0.5 * (u @ u), u.copy(), None
...     def full(self, u):
...         return np.array([[u[0], u[1], 0.0]])
>>> res = lbfgs(Bowl(), np.array([1.0, -2.0]))
>>> res.status, res.x.shape, len(res.history) == res.nit + 1
(0, (1, 3), True)
>>> bool(fire(Bowl(), np.array([1.0, -2.0]), gtol_abs=1e-8).grad_norm <= 1e-8)
True
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from springfem.solvers.record import GradientRun, Halt, NonFinite, Recorder, counted, maxnorm

__all__ = ["lbfgs", "fire"]

# FIRE parameters of Bitzek et al., PRL 97, 170201 (2006), p. 2.
N_MIN = 5
F_INC = 1.1
F_DEC = 0.5
ALPHA_START = 0.1
F_ALPHA = 0.99
DT_MAX_FACTOR = 10.0
# FIRE gives up (status 2) once dt has shrunk below this fraction of its initial value.
DT_COLLAPSE = 1e-8


def lbfgs(problem, u0, *, gtol_abs=1e-10, maxiter=10000, callback=None, maxcor=20, history=None):
    """Minimise with scipy's L-BFGS-B and the analytic gradient.

    L-BFGS-B's ``gtol`` (``pgtol``) is the max-norm of the projected gradient, which without
    bounds is the max-norm of the gradient, the same test as ours. The relative energy
    decrease test is switched off (``ftol=0``), so the run stops early only when the energy
    does not decrease at all, reported as status 2. The line search needs a measurable
    energy decrease, about ``|g|**2 / k``, so on a prestressed network whose energy is large
    compared with that, it fails (status 2) before reaching a very small ``gtol``: for
    E ~ 1e-3 k a^2 near ``|g| ~ 1e-9`` k a. FIRE and Newton do not have this floor.

    Parameters
    ----------
    problem : Problem
        Reduced problem with ``n``, ``evaluate(u, order)`` and ``full(u)``.
    u0 : array_like, shape (n,)
        Starting unknowns.
    gtol_abs : float
        Stop when the gradient max-norm is ``<= gtol_abs`` (absolute: energy / length).
    maxiter : int
        Maximum iterations; energy/gradient evaluations are capped at ``20 * maxiter + 100``.
    callback : callable, optional
        ``callback(intermediate_result)`` after every iteration, with a `RelaxResult`;
        a true return value or StopIteration stops the run (status 3).
    maxcor : int
        Number of correction pairs kept by L-BFGS.
    history : History, optional
        Record to append to; a new one by default.

    Returns
    -------
    RelaxResult
        With ``method="lbfgs"``, ``nfactor=0`` and the final unknowns in ``u``.

    Raises
    ------
    ValueError
        If ``u0`` or the energy or gradient at ``u0`` is not finite.
    """
    problem = counted(problem)
    run = GradientRun(problem, u0, Recorder(problem, "lbfgs", "none", gtol_abs, callback,
                                              history=history))
    if maxnorm(run.g) <= gtol_abs or maxiter <= 0:
        return run.result(1)
    cache = {"u": run.u.copy(), "E": run.E, "g": run.g}

    def fun(u):
        if not np.array_equal(u, cache["u"]):
            E, g = run.evaluate(u)
            cache.update(u=u.copy(), E=E, g=g)
        return cache["E"], cache["g"].copy()

    def scipy_callback(xk):
        # The line search ends by evaluating the accepted point, so the cache normally holds it.
        E, g = fun(xk)
        run.accept(xk, E, g)

    options = {
        "maxcor": maxcor,
        "ftol": 0.0,
        "gtol": gtol_abs,
        "maxiter": maxiter,
        "maxfun": 20 * maxiter + 100,
    }
    try:
        res = minimize(
            fun, run.u.copy(), jac=True, method="L-BFGS-B", callback=scipy_callback, options=options
        )
    except Halt:
        return run.result(3)
    except NonFinite as err:
        return run.result(4, f"{err} at a trial point in iteration {run.nit + 1}")
    detail = "L-BFGS-B: " + str(res.message).rstrip(": ")
    if str(res.message).startswith("ABNORMAL"):
        detail += ", the line search failed (often the round-off floor of the energy)"
    return run.result(1 if res.status == 1 else 2, detail)


def fire(
    problem, u0, *, gtol_abs=1e-10, maxiter=100000, callback=None, dt=None, dt_max=None,
    history=None
):
    """Minimise with FIRE, the fast inertial relaxation engine.

    FIRE of Bitzek et al., PRL 97, 170201 (2006), with its standard parameters
    (N_min = 5, f_inc = 1.1, f_dec = 0.5, alpha_start = 0.1, f_alpha = 0.99,
    dt_max = 10 dt) and unit masses. Each iteration is one semi-implicit (symplectic) Euler
    step, ``v += dt F; u += dt v``, followed by the FIRE steps F1-F4 at the new point: mix
    ``v <- (1 - alpha) v + alpha |v| F/|F|`` if ``P = F.v > 0`` (growing dt and shrinking
    alpha after more than N_min such steps), else halve dt and set ``v = 0``.

    Parameters
    ----------
    problem : Problem
        Reduced problem with ``n``, ``evaluate(u, order)`` and ``full(u)``.
    u0 : array_like, shape (n,)
        Starting unknowns.
    gtol_abs : float
        Stop when the gradient max-norm is ``<= gtol_abs`` (absolute: energy / length).
    maxiter : int
        Maximum MD steps (one energy and gradient evaluation each).
    callback : callable, optional
        ``callback(intermediate_result)`` after every step, with a `RelaxResult`; a true
        return value or StopIteration stops the run (status 3).
    dt : float, optional
        Initial time step, in units of sqrt(m / k) with unit masses m. By default
        ``0.1 / sqrt(k_max)`` with k_max the Gershgorin bound on the Hessian at ``u0``
        (one extra Hessian evaluation), or 0.1, right for unit spring constants, if the
        problem gives no Hessian.
    dt_max : float, optional
        Largest time step; ``10 * dt`` by default.
    history : History, optional
        Record to append to; a new one by default.

    Returns
    -------
    RelaxResult
        With ``method="fire"``, ``nfactor=0`` and the final unknowns in ``u``. Status 2
        means dt collapsed below ``1e-8`` of its initial value (no progress).

    Raises
    ------
    ValueError
        If ``u0`` or the energy or gradient at ``u0`` is not finite, or ``dt <= 0``.
    """
    problem = counted(problem)
    run = GradientRun(problem, u0, Recorder(problem, "fire", "none", gtol_abs, callback,
                                              history=history))
    dt = _fire_dt(problem, run.u) if dt is None else float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive and finite, got {dt}")
    dt0 = dt
    dt_max = DT_MAX_FACTOR * dt if dt_max is None else float(dt_max)
    u, F = run.u.copy(), -run.g
    v, alpha, npos = np.zeros_like(u), ALPHA_START, 0
    try:
        while maxnorm(run.g) > gtol_abs:
            if run.nit >= maxiter:
                return run.result(1)
            if dt < DT_COLLAPSE * dt0:
                return run.result(2, f"FIRE time step collapsed to {dt:.3g}")
            v += dt * F  # semi-implicit Euler: velocity from the old force, ...
            u = u + dt * v  # ... position from the new velocity
            E, g = run.evaluate(u)
            F = -g
            run.accept(u, E, g)
            P = F @ v  # F1
            if P > 0:
                v = (1.0 - alpha) * v + alpha * np.linalg.norm(v) / np.linalg.norm(F) * F  # F2
                npos += 1
                if npos > N_MIN:  # F3
                    dt, alpha = min(dt * F_INC, dt_max), alpha * F_ALPHA
            else:  # F4
                npos, dt, alpha = 0, dt * F_DEC, ALPHA_START
                v[:] = 0.0
    except Halt:
        return run.result(3)
    except NonFinite as err:
        return run.result(4, f"{err} at step {run.nit + 1}")
    return run.result(0)


def _fire_dt(problem, u):
    """Initial FIRE step 0.1 / sqrt(k_max), k_max the Gershgorin bound on H(u); 0.1 without H."""
    _, _, H = problem.evaluate(u, 2)
    if H is None:
        return 0.1
    k_max = float(np.max(np.asarray(abs(H).sum(axis=1)), initial=0.0))
    return 0.1 / np.sqrt(k_max) if np.isfinite(k_max) and k_max > 0 else 0.1
