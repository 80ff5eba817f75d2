"""The one entry point for every minimiser and linear-algebra backend: :func:`relax`."""

from __future__ import annotations

import warnings

import numpy as np

from springfem.energy.constraints import Constraints
from springfem.energy.model import force_unit
from springfem.energy.problem import Problem
from springfem.errors import ConvergenceWarning
from springfem.progress import stage
from springfem.solvers import linalg
from springfem.solvers.methods import MAXITER, METHODS, SUBPROBLEMS, get_method
from springfem.solvers.record import counted
from springfem.solvers.threads import blas_threads, threads_for

__all__ = ["relax", "is_problem", "force_unit", "absolute_gtol", "METHODS", "MAXITER", "GTOL",
           "SUBPROBLEMS"]

#: Default convergence tolerance: gradient max-norm in units of the force unit k a.
GTOL = 1e-10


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


def is_problem(obj):
    """True for a prebuilt problem (``n``, ``scale``, ``evaluate``, ``full``, ``force_unit``).

    :func:`relax` relaxes such an object as it is instead of building a
    :class:`springfem.energy.problem.Problem` from a model.
    """
    return all(hasattr(obj, name) for name in ("n", "scale", "evaluate", "full", "force_unit"))


def relax(model, x0=None, method="newton", *, backend=None, constraints=None, gtol=GTOL,
          gtol_abs=None, maxiter=None, callback=None, progress=None, **options):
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
    method : str
        A name of :data:`springfem.solvers.methods.METHODS`: ``"newton"`` (default),
        trust-region Newton, Steihaug-Toint PCG preconditioned by a lagged factor
        (:mod:`springfem.solvers.lagged`) or the exact shifted-factorisation subproblem;
        ``"flow"``, the implicit overdamped gradient flow, then Newton in the minimum's
        basin (the physical relaxation: use it when which minimum is found matters);
        ``"lbfgs"``, scipy's L-BFGS-B; ``"fire"``, FIRE (Bitzek et al. 2006);
        ``"plbfgs"``, L-BFGS preconditioned by a lagged factor of the Hessian.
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
        iteration; a true return value, or raising StopIteration, stops the run (status 3).
    progress : None, bool or file-like
        Show the stage ``relax``: iteration, energy and gradient max-norm, live
        (:mod:`springfem.progress`). None (default): as the code around it, which is off
        unless :func:`springfem.progress.showing` or an enclosing call turned it on; True:
        on ``sys.stderr``; a stream: there.
    **options
        The method's options, with their defaults, checks and units in
        :data:`springfem.solvers.methods.METHODS` (``METHODS[method].options``; the
        ``[solver]`` table of the scene reference lists them), e.g. ``radius`` and
        ``subproblem`` (newton, flow), ``tol`` and ``steps`` (flow), ``maxcor`` (lbfgs,
        plbfgs); the backend options ``ordering`` (cholmod), ``cg_tol`` and ``cg_maxiter``
        (krylov) go with every method that has a backend. An unknown option is a TypeError,
        a bad value an :class:`springfem.errors.InputError` (a ValueError) naming it.

    Returns
    -------
    RelaxResult
        ``x`` (N, 3), ``energy`` (also ``fun``), ``jac`` (N, 3), ``grad_norm``, ``nit``,
        ``nfev``, ``njev``, ``nhev``, ``nfactor``, ``nsolve``, ``converged``, ``status``,
        ``message``, ``method``, ``backend``, ``history`` (and ``levels`` with
        ``multilevel=True``).

    Warns
    -----
    springfem.errors.ConvergenceWarning
        When the run stopped at ``maxiter`` before converging (``status == 1``).
    """
    get_method(method)
    if is_problem(model):
        if x0 is not None or constraints is not None:
            raise ValueError("a prebuilt problem carries its start and constraints: pass "
                             "x0=None and constraints=None")
        unit = model.force_unit
        gtol = _absolute(unit, gtol, gtol_abs)
        with blas_threads(threads_for(model.n)):
            res = _shown(model, method, backend, gtol, maxiter, callback, progress, options)
        return _warn_at_maxiter(res, gtol, unit)
    gtol = absolute_gtol(model, gtol, gtol_abs)  # what the solvers receive: absolute
    if x0 is None:
        x0 = model.lattice.points
    if constraints is not None and not isinstance(constraints, Constraints):
        raise TypeError("constraints must be a springfem.Constraints")
    problem = Problem(model, x0, constraints)
    _check_gtol(model, problem.x_base, gtol, absolute=gtol_abs is not None)
    with blas_threads(threads_for(problem.n)):
        res = _shown(problem, method, backend, gtol, maxiter, callback, progress, options)
    return _warn_at_maxiter(res, gtol, force_unit(model))


def _warn_at_maxiter(res, gtol_abs, unit):
    """``res``, with a :class:`ConvergenceWarning` when it stopped at its iteration limit."""
    if res.status == 1:
        warnings.warn(f"{res.method} stopped at maxiter = {res.nit} iterations before "
                      f"converging: gradient max-norm {res.grad_norm / unit:.2g} k a, above "
                      f"gtol = {gtol_abs / unit:.2g} k a; raise maxiter, or for a prestrained "
                      "sheet from flat use the multilevel start (multilevel=True; in a scene "
                      "[solver] multilevel = true)",
                      ConvergenceWarning, stacklevel=3)
    return res


def _shown(problem, name, backend, gtol_abs, maxiter, callback, progress, options):
    """:func:`_solve` inside the progress stage ``relax``, which sees every iteration."""
    limit = get_method(name).maxiter if maxiter is None else maxiter
    with stage("relax", progress=progress, limit=limit) as shown:
        if not shown.shown:
            return _solve(problem, name, backend, gtol_abs, maxiter, callback, options)

        def both(result):
            shown.callback(result)
            return None if callback is None else callback(result)

        return _solve(problem, name, backend, gtol_abs, maxiter, both, options)


def _solve(problem, name, backend, gtol_abs, maxiter, callback, options):
    """Run method ``name`` on ``problem`` from its base positions (``relax`` after checks)."""
    m = get_method(name)
    maxiter = m.maxiter if maxiter is None else int(maxiter)
    if maxiter < 0:
        raise ValueError("maxiter must be >= 0")
    if not m.backends:
        if backend not in (None, "none"):
            raise ValueError(f"method {name!r} uses no linear-algebra backend")
        backend = None
    else:
        backend = linalg.default_backend(problem.n) if backend is None else backend
        if backend not in m.backends:
            raise ValueError(f"backend must be one of {m.backends}, got {backend!r}")
    given = m.check_options(options)
    opts = {o.name: o.default for o in m.all_options() if o.default is not None}
    opts.update(given)
    # counted here too, so that a registered method's Recorder reports the counts as well
    return m.run(counted(problem), np.zeros(problem.n), gtol_abs=gtol_abs, maxiter=maxiter,
                 callback=callback, backend=backend, **opts)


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
