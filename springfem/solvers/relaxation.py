"""The one entry point for every minimiser and linear-algebra backend: :func:`relax`."""

from __future__ import annotations

import warnings

import numpy as np

from springfem.energy.constraints import Constraints
from springfem.energy.problem import Problem
from springfem.solvers import linalg
from springfem.solvers.threads import blas_threads, threads_for

__all__ = ["relax", "is_problem", "force_unit", "absolute_gtol", "METHODS", "MAXITER", "GTOL",
           "SUBPROBLEMS"]

METHODS = ("newton", "flow", "lbfgs", "fire", "plbfgs")

#: Default iteration limits per method. The flow's steps grow as tol^(-1/2): at its default
#: tol = 1e-5 the 7 x 7 puckered sheet placed on a 1.9 pi cylinder takes about 2000.
MAXITER = {"newton": 1000, "flow": 20_000, "lbfgs": 100_000, "fire": 1_000_000,
           "plbfgs": 100_000}

#: Default convergence tolerance: gradient max-norm in units of the force unit k a.
GTOL = 1e-10


def force_unit(model):
    """The force unit ``k a`` of a model (energy / length), which ``gtol`` is measured in.

    ``k`` is the mean spring stiffness and ``a`` the lattice spacing; 1 for a lattice
    without springs.

    Examples
    --------
    >>> from springfem import Model, lattices
    >>> force_unit(Model(lattices.equilateral(3, 3, a=2.0, k=5.0)))
    10.0
    """
    k = model.lattice.stiffness
    if not len(k):
        return 1.0
    return float(np.mean(k)) * float(model.lattice.a)


def absolute_gtol(model, gtol=GTOL, gtol_abs=None):
    """The absolute gradient max-norm (energy / length) a run stops at.

    Parameters
    ----------
    model : springfem.Model
    gtol : float
        Tolerance in units of :func:`force_unit` (k a): scale-free, the same sheet at any
        ``a`` and ``k`` stops at the same relative distance from its minimum.
    gtol_abs : float, optional
        An absolute tolerance (energy / length); when given it is used as is and ``gtol``
        is ignored.

    Returns
    -------
    float
    """
    return _absolute(force_unit(model), gtol, gtol_abs)


def _absolute(unit, gtol, gtol_abs):
    """``gtol_abs`` when given, else ``gtol`` times the force unit; both checked positive."""
    for name, v in (("gtol", gtol), ("gtol_abs", gtol_abs)):
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be positive, got {v!r}")
    if gtol_abs is not None:
        return float(gtol_abs)
    return float(gtol) * unit


def _unit(problem):
    """The force unit of a problem: its own, or that of the model it restricts."""
    unit = getattr(problem, "force_unit", None)
    return force_unit(problem.model) if unit is None else unit


def is_problem(obj):
    """True for a prebuilt problem (``n``, ``scale``, ``evaluate``, ``full``, ``force_unit``).

    :func:`relax` relaxes such an object as it is instead of building a
    :class:`springfem.energy.problem.Problem` from a model.
    """
    return all(hasattr(obj, name) for name in ("n", "scale", "evaluate", "full", "force_unit"))


def relax(model, x0=None, method="newton", *, backend=None, constraints=None, gtol=GTOL,
          gtol_abs=None, maxiter=None, callback=None, **options):
    """Relax a model (or a prebuilt problem) to a nearby local minimum of its energy.

    Parameters
    ----------
    model : springfem.Model or problem
        The energy. A *prebuilt problem* is any object with the interface of
        :class:`springfem.energy.problem.Problem` (see :func:`is_problem`): ``n`` (number of
        unknowns), ``scale`` (typical length), ``evaluate(u, order) -> (E, g, H)`` over the
        unknowns ``u`` (shape (n,)), ``full(u)`` (node positions) and ``force_unit`` (the
        unit ``gtol`` is measured in), e.g. :class:`springfem.analysis.periodic.PeriodicProblem`.
        It is relaxed from ``u = 0`` (its own base state); ``x0`` and ``constraints`` must
        then be None, and ``gtol`` is not checked against round-off.
    x0 : array_like, shape (N, 3) or (3N,), optional
        Start positions (default: the lattice's points).
    method : {"newton", "flow", "lbfgs", "fire", "plbfgs"}
        ``newton``: trust-region Newton (default): Steihaug-Toint PCG on the current
        Hessian, preconditioned by the lagged factor of an earlier shifted Hessian
        (:mod:`springfem.solvers.lagged`), or the exact shifted-factorisation subproblem with
        ``subproblem="exact"``;
        ``flow``: implicit overdamped gradient flow, then Newton in the minimum's basin (the
        physical relaxation: use it when which minimum is found matters);
        ``lbfgs``: scipy's L-BFGS-B; ``fire``: FIRE (Bitzek et al. 2006); ``plbfgs``:
        L-BFGS preconditioned by a lagged factor of the Hessian (:mod:`springfem.solvers.plbfgs`).
    backend : {"cholmod", "krylov", "scipy"}, optional
        Linear algebra for ``newton``, ``flow`` and ``plbfgs``. Default: ``cholmod`` when
        scikit-sparse is installed, else a fallback (with one warning).
    constraints : springfem.Constraints, optional
        Fixed / line / plane / prescribed nodes, removed from the unknowns.
    gtol : float
        Converged when the gradient max-norm over the unknowns is <= ``gtol`` k a
        (:func:`force_unit`: k the mean spring stiffness, a the lattice spacing), so the
        same tolerance means the same at every scale of a and k.
    gtol_abs : float, optional
        An absolute tolerance instead (energy / length, the gradient's own unit); overrides
        ``gtol``. A RuntimeWarning says when the absolute tolerance used is below the
        gradient's round-off (coordinates far from the origin) or looser than 1e-5 k a.
    maxiter : int, optional
        Iteration limit (default depends on the method).
    callback : callable, optional
        Called with an intermediate :class:`~springfem.solvers.result.RelaxResult` after each
        iteration; returning True stops the run (status 3).
    **options
        Method options: ``radius``, ``max_radius`` (newton, flow's final phase);
        ``subproblem`` (``"cg"``, default, or ``"exact"``), ``refresh`` (PCG iterations
        above which the lagged factor is renewed, default 20 on direct backends) and
        ``cg_iterations`` (PCG iterations per subproblem, default 40) (newton, flow's final
        phase); ``tol``,
        ``rtol``, ``basin``, ``dt``, ``extrapolate`` and ``steps`` (``"pcg"`` or
        ``"direct"``) (flow); ``ordering`` (cholmod);
        ``maxcor`` (lbfgs, plbfgs); ``refactor_every``, ``maxstep`` (plbfgs); ``dt``, ``dt_max``
        (fire); ``escape_saddles`` (newton, default True: step off saddles; False accepts
        any stationary point, see :func:`springfem.solvers.newton.newton`).

    Returns
    -------
    RelaxResult
        ``x`` (N, 3), ``energy``, ``grad_norm``, ``nit``, ``nfactor``, ``converged``,
        ``status``, ``message``, ``method``, ``backend``, ``history``.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if is_problem(model):
        if x0 is not None or constraints is not None:
            raise ValueError("a prebuilt problem carries its start and constraints: pass "
                             "x0=None and constraints=None")
        gtol = _absolute(model.force_unit, gtol, gtol_abs)
        with blas_threads(threads_for(model.n)):
            return _solve(model, method, backend, gtol, maxiter, callback, options)
    gtol = absolute_gtol(model, gtol, gtol_abs)  # what the solvers receive: absolute
    if x0 is None:
        x0 = model.lattice.points
    if constraints is not None and not isinstance(constraints, Constraints):
        raise TypeError("constraints must be a springfem.Constraints")
    problem = Problem(model, x0, constraints)
    _check_gtol(model, problem.x_base, gtol, absolute=gtol_abs is not None)
    with blas_threads(threads_for(problem.n)):
        return _solve(problem, method, backend, gtol, maxiter, callback, options)


def _solve(problem, method, backend, gtol, maxiter, callback, options):
    """Run ``method`` on ``problem`` from its base positions (``relax`` after validation)."""
    u0 = np.zeros(problem.n)
    maxiter = MAXITER[method] if maxiter is None else int(maxiter)
    if maxiter < 0:
        raise ValueError("maxiter must be >= 0")
    if method in ("lbfgs", "fire"):
        from springfem.solvers import baselines

        if backend not in (None, "none"):
            raise ValueError(f"method {method!r} uses no linear-algebra backend")
        solver = baselines.lbfgs if method == "lbfgs" else baselines.fire
        return solver(problem, u0, gtol=gtol, maxiter=maxiter, callback=callback, **options)
    backend = linalg.default_backend(problem.n) if backend is None else backend
    if backend not in linalg.BACKENDS:
        raise ValueError(f"backend must be one of {linalg.BACKENDS}, got {backend!r}")
    if method == "plbfgs":
        from springfem.solvers.plbfgs import plbfgs

        factor = _factor(backend, options, problem)
        return plbfgs(problem, u0, factor, gtol=gtol, maxiter=maxiter, callback=callback,
                      backend=backend, **options)
    factor, subproblem = _linear_algebra(backend, options, problem)
    kw = {k: options.pop(k) for k in ("radius", "max_radius") if k in options}
    if method == "newton":
        if "escape_saddles" in options:
            kw["escape_saddles"] = bool(options.pop("escape_saddles"))
        if options:
            raise TypeError(f"unknown options for newton: {sorted(options)}")
        from springfem.solvers.newton import newton

        return newton(problem, u0, subproblem, gtol=gtol, maxiter=maxiter, callback=callback,
                      backend=backend, **kw)
    from springfem.solvers.flow import flow

    unknown = set(options) - {"tol", "rtol", "basin", "dt", "extrapolate", "steps"}
    if unknown:
        raise TypeError(f"unknown options for flow: {sorted(unknown)}")
    return flow(problem, u0, factor, subproblem, gtol=gtol, maxiter=maxiter, callback=callback,
                backend=backend, **kw, **options)


def _check_gtol(model, x, gtol, absolute=True):
    """Warn when ``gtol`` (absolute) is below the gradient's round-off, or (given as an
    absolute tolerance) loose for k a."""
    k = model.lattice.stiffness
    if not len(k):
        return
    extent = float(np.max(np.abs(x), initial=0.0))
    floor = np.finfo(float).eps * float(np.max(k)) * extent
    unit = force_unit(model)
    if gtol < floor:
        warnings.warn(f"gtol = {gtol:.3g} is below the round-off of the gradient (about "
                      f"{floor:.1g} for coordinates up to {extent:.3g} and stiffness up to "
                      f"{np.max(k):.3g}): the run will likely stop with 'no further progress "
                      "possible'; move the sheet near the origin or raise gtol",
                      RuntimeWarning, stacklevel=3)
    elif absolute and gtol >= 1e-5 * unit:
        warnings.warn(f"gtol = {gtol:.3g} is an absolute gradient max-norm, {gtol / unit:.2g} "
                      f"in units of k a = {unit:.3g} here: the run may stop far from the "
                      "minimum; pass a relative gtol (units of k a, e.g. 1e-10)",
                      RuntimeWarning, stacklevel=3)


#: Trust-region subproblems of ``newton`` and of the flow's final Newton phase (option
#: ``subproblem``); the first is the default.
SUBPROBLEMS = ("cg", "exact")


def _linear_algebra(backend, options, problem):
    """The (factor, trust-region subproblem) pair for a backend; pops its options."""
    from springfem.solvers.lagged import LaggedNewtonCG
    from springfem.solvers.newton import DirectSubproblem

    kind = options.pop("subproblem", SUBPROBLEMS[0])
    if kind not in SUBPROBLEMS:
        raise ValueError(f"subproblem must be one of {SUBPROBLEMS}, got {kind!r}")
    lagged = {k: options.pop(k) for k in ("refresh", "cg_iterations") if k in options}
    if "cg_iterations" in lagged:
        lagged["maxiter"] = lagged.pop("cg_iterations")
    lagged["force_unit"] = _unit(problem)
    factor = _factor(backend, options, problem)
    if backend == "krylov":
        from springfem.solvers import krylov

        sub = krylov.SteihaugSubproblem(factor) if kind == "exact" else None
    else:
        sub = DirectSubproblem(factor) if kind == "exact" else None
    return factor, LaggedNewtonCG(factor, **lagged) if sub is None else sub


def _factor(backend, options, problem):
    """The factor object of a backend; pops its options."""
    if backend == "krylov":
        from springfem.solvers import krylov

        kopts = {k: options.pop(k) for k in ("cg_tol", "cg_maxiter") if k in options}
        if getattr(problem, "constraints", None) is not None and \
                problem.constraints.selection_only:
            # Rigid-body modes of the start as AMG near-null space: 2-3x fewer CG iterations
            # than translations alone on thin sheets (``springfem bench krylov``).
            kopts["near_null"] = krylov.rigid_body_modes(problem.x_base, dofs=problem.free_dofs)
        return krylov.KrylovFactor(**kopts)
    fopts = {"ordering": options.pop("ordering")} if "ordering" in options else {}
    if backend == "cholmod" and not linalg.have_cholmod():
        raise ValueError("backend 'cholmod' needs scikit-sparse, which is not installed")
    return linalg.make_factor(backend, **fopts)
