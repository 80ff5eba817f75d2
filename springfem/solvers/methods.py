"""The table of minimisers: each method's function, options, defaults, checks and backends.

:func:`springfem.relax`, a scene's ``[solver]`` table (its keys, defaults and checks),
``relax_options`` and the option table of the scene reference are all read off
:data:`METHODS`. A new minimiser is one module with a function

``run(problem, u0, *, gtol_abs, maxiter, callback, backend, **options) -> RelaxResult``

(``problem`` as :func:`springfem.relax` builds it, ``u0`` the start in its unknowns,
``gtol_abs`` the absolute gradient max-norm to stop at, ``backend`` None for a method
without linear algebra, else the factor's name), and one :func:`register` call naming it
(or an entry in :data:`METHODS` here). Its result is built by a
:class:`springfem.solvers.record.Recorder`.

Examples
--------
>>> METHODS["flow"].option("scheme").default
'rodas4'
>>> sorted(o.name for o in METHODS["fire"].options)
['dt', 'dt_max']
>>> METHODS["newton"].check_options({"radius": -1.0})
Traceback (most recent call last):
...
springfem.errors.InputError: radius: expected a number > 0, got -1.0
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from numbers import Integral, Real

import numpy as np

from springfem.energy.model import force_unit
from springfem.errors import InputError
from springfem.solvers import linalg
from springfem.solvers.baselines import fire, lbfgs
from springfem.solvers.flow import SCHEMES, STEPS, flow
from springfem.solvers.lagged import LaggedNewtonCG
from springfem.solvers.multilevel import multilevel_start
from springfem.solvers.newton import DirectSubproblem, newton
from springfem.solvers.plbfgs import plbfgs
from springfem.solvers.steihaug import SteihaugSubproblem

__all__ = ["Option", "Method", "METHODS", "MAXITER", "SUBPROBLEMS", "PRECONDITIONERS",
           "PROJECTED_MIN_UNKNOWNS", "register",
           "unregister", "get_method", "factor_and_subproblem", "problem_force_unit",
           "BACKEND_OPTIONS", "positive", "nonnegative", "integer", "boolean", "one_of"]

#: Trust-region subproblems of ``newton`` and of the flow's final Newton phase (option
#: ``subproblem``); the first is the default.
SUBPROBLEMS = ("cg", "exact")
#: What the lagged factor of the ``"cg"`` subproblem factorises (option ``preconditioner``);
#: the first is the default.
PRECONDITIONERS = ("auto", "shifted", "projected", "projected-bars")
#: Unknowns from which ``preconditioner = "auto"`` takes ``"projected-bars"`` (below it
#: ``"shifted"``): ``springfem bench relax`` (benchmarks/RELAX.md) measured the two equal at
#: 3e3 unknowns, ``"shifted"`` 1.2-1.4x faster at 300 and ``"projected-bars"`` 1.35x faster
#: at 3e4 and 2.6x at 3e5.
PROJECTED_MIN_UNKNOWNS = 10_000


# --------------------------------------------------------------------------------------
# checks: each takes (key, value) and returns the clean value or raises InputError(key, ...)
# --------------------------------------------------------------------------------------


def _show(v):
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def _real(v):
    return isinstance(v, Real) and not isinstance(v, bool) and math.isfinite(v)


def positive(key, v):
    """A finite number > 0, as float."""
    if not (_real(v) and v > 0):
        raise InputError(key, f"expected a number > 0, got {_show(v)}")
    return float(v)


positive.kind = "number > 0"


def nonnegative(key, v):
    """A finite number >= 0, as float."""
    if not (_real(v) and v >= 0):
        raise InputError(key, f"expected a number >= 0, got {_show(v)}")
    return float(v)


nonnegative.kind = "number >= 0"


def integer(lo):
    """The check of an integer >= ``lo``."""
    def check(key, v):
        if not isinstance(v, Integral) or isinstance(v, bool) or v < lo:
            raise InputError(key, f"expected an integer >= {lo}, got {_show(v)}")
        return int(v)
    check.__doc__ = f"An integer >= {lo}, as int."
    check.kind = f"integer >= {lo}"
    return check


def boolean(key, v):
    """``True`` or ``False`` (numpy booleans too), as bool."""
    if not isinstance(v, bool) and type(v).__name__ != "bool_":
        raise InputError(key, f"expected true or false, got {_show(v)}")
    return bool(v)


boolean.kind = "boolean"


def one_of(*values):
    """The check of one of the strings ``values``."""
    def check(key, v):
        if not isinstance(v, str) or v not in values:
            listed = ", ".join(repr(c) for c in values)
            raise InputError(key, f"expected one of {listed}, got {_show(v)}")
        return v
    check.__doc__ = f"One of {', '.join(map(repr, values))}."
    check.values = values
    check.kind = "string"
    return check


# --------------------------------------------------------------------------------------
# the table
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Option:
    """An option of a method.

    Attributes
    ----------
    name : str
        The keyword of :func:`springfem.relax` and the key of a scene's ``[solver]``.
    check : callable
        ``check(key, value) -> clean value``; raises :class:`springfem.errors.InputError`.
    default : object
        The value used when the option is not given; None: the method chooses.
    doc : str
        What it does, with units.
    unset : str
        What happens when it is not given and ``default`` is None.
    """

    name: str
    check: Callable
    default: object = None
    doc: str = ""
    unset: str = "not set"

    @property
    def kind(self):
        """What values it takes (``"number > 0"``)."""
        return getattr(self.check, "kind", "")


@dataclass(frozen=True)
class Method:
    """A minimiser of :func:`springfem.relax`.

    Attributes
    ----------
    name : str
        The value of ``method=`` and of ``[solver] method``.
    run : callable
        ``run(problem, u0, *, gtol_abs, maxiter, callback, backend, **options)``.
    maxiter : int
        The default iteration limit.
    doc : str
        One line on what it is.
    backends : tuple of str
        The linear-algebra backends it runs on (empty: none); each of them also takes the
        options of :data:`BACKEND_OPTIONS`.
    options : tuple of Option
    """

    name: str
    run: Callable
    maxiter: int
    doc: str
    backends: tuple = ()
    options: tuple = field(default_factory=tuple)

    def all_options(self):
        """Its options, then those of its backends."""
        return self.options + (BACKEND_OPTIONS if self.backends else ())

    def option(self, name):
        """The option called ``name`` (KeyError if it has none)."""
        for o in self.all_options():
            if o.name == name:
                return o
        raise KeyError(name)

    def check_options(self, options, where=""):
        """Checked copies of ``options`` (unknown names: TypeError naming the known ones)."""
        known = {o.name: o for o in self.all_options()}
        unknown = sorted(set(options) - set(known))
        if unknown:
            raise TypeError(f"unknown options for {self.name}: {unknown} (it takes "
                            f"{sorted(known) or 'none'})")
        return {k: known[k].check(f"{where}{k}", v) for k, v in options.items()}


def _newton(problem, u0, *, gtol_abs, maxiter, callback, backend, radius=None,
            max_radius=None, escape_saddles=True, multilevel=None, **linear_algebra):
    def run(p, gtol, cb, u=None):  # every level with the same settings, from its base state
        _, sub = factor_and_subproblem(backend, linear_algebra, p)
        return newton(p, np.zeros(p.n) if u is None else u, sub, gtol_abs=gtol,
                      maxiter=maxiter, callback=cb, backend=backend, radius=radius,
                      max_radius=max_radius, escape_saddles=escape_saddles)

    if not multilevel:
        return run(problem, gtol_abs, callback, u0)
    u0, levels = multilevel_start(problem, u0, run, gtol_abs)
    res = run(problem, gtol_abs, callback, u0)
    res["levels"] = levels
    return res


def _flow(problem, u0, *, gtol_abs, maxiter, callback, backend, radius=None, max_radius=None,
          subproblem=None, refresh=None, cg_iterations=None, **options):
    la = {k: options.pop(k) for k in [o.name for o in BACKEND_OPTIONS] if k in options}
    la.update(subproblem=subproblem, refresh=refresh, cg_iterations=cg_iterations,
              preconditioner=options.pop("preconditioner", None))
    factor, sub = factor_and_subproblem(backend, la, problem)
    return flow(problem, u0, factor, sub, gtol_abs=gtol_abs, maxiter=maxiter,
                callback=callback, backend=backend, radius=radius, max_radius=max_radius,
                **options)


def _plbfgs(problem, u0, *, gtol_abs, maxiter, callback, backend, **options):
    la = {k: options.pop(k) for k in [o.name for o in BACKEND_OPTIONS] if k in options}
    return plbfgs(problem, u0, _factor(backend, la, problem), gtol_abs=gtol_abs,
                  maxiter=maxiter, callback=callback, backend=backend, **options)


def _lbfgs(problem, u0, *, gtol_abs, maxiter, callback, backend, **options):
    return lbfgs(problem, u0, gtol_abs=gtol_abs, maxiter=maxiter, callback=callback, **options)


def _fire(problem, u0, *, gtol_abs, maxiter, callback, backend, **options):
    return fire(problem, u0, gtol_abs=gtol_abs, maxiter=maxiter, callback=callback, **options)


def factor_and_subproblem(backend, options, problem):
    """The factor of a backend and the trust-region subproblem on it.

    Parameters
    ----------
    backend : str
        One of :data:`springfem.solvers.linalg.BACKENDS`.
    options : dict
        ``subproblem`` (``"cg"`` when unset: :class:`~springfem.solvers.lagged.LaggedNewtonCG`;
        ``"exact"``: :class:`~springfem.solvers.newton.DirectSubproblem`, or Steihaug CG on
        the Krylov backend), ``refresh``, ``cg_iterations`` and :data:`BACKEND_OPTIONS`.
    problem : object
        The problem to be solved (its force unit scales the lagged CG's tolerance).

    Returns
    -------
    factor, subproblem
    """
    options = dict(options)
    kind = options.pop("subproblem", None) or SUBPROBLEMS[0]
    preconditioner = options.pop("preconditioner", None) or PRECONDITIONERS[0]
    if preconditioner == "auto":
        large = problem.n >= PROJECTED_MIN_UNKNOWNS and hasattr(problem, "projected_hessian")
        preconditioner = "projected-bars" if large and kind != "exact" else "shifted"
    lagged = {"refresh": options.pop("refresh", None),
              "maxiter": options.pop("cg_iterations", None)}
    lagged = {k: v for k, v in lagged.items() if v is not None}
    lagged["force_unit"] = problem_force_unit(problem)
    if preconditioner != "shifted":
        if kind == "exact":
            raise ValueError(f"preconditioner {preconditioner!r} is the lagged CG "
                             "subproblem's: it does not combine with subproblem 'exact'")
        if not hasattr(problem, "projected_hessian"):
            raise ValueError(f"preconditioner {preconditioner!r} needs element Hessians, "
                             f"which {type(problem).__name__} does not give: use the "
                             f"default preconditioner 'shifted'")
        lagged["matrix"] = functools.partial(
            problem.projected_hessian, which="bars" if preconditioner == "projected-bars"
            else "all")
    factor = _factor(backend, options, problem)
    if kind == "exact":
        if backend == "krylov":
            return factor, SteihaugSubproblem(factor)
        return factor, DirectSubproblem(factor)
    return factor, LaggedNewtonCG(factor, **lagged)


def _factor(backend, options, problem):
    """The factor object of a backend, with its options (:data:`BACKEND_OPTIONS`)."""
    options = {k: v for k, v in options.items() if v is not None}
    if backend == "krylov":
        from springfem.solvers import krylov  # pyamg: only when the backend runs

        kopts = {k: options[k] for k in ("cg_tol", "cg_maxiter") if k in options}
        if getattr(problem, "constraints", None) is not None and \
                problem.constraints.selection_only:
            # Rigid-body modes of the start as AMG near-null space: 2-3x fewer CG iterations
            # than translations alone on thin sheets (``springfem bench krylov``).
            kopts["near_null"] = krylov.rigid_body_modes(problem.x_base, dofs=problem.free_dofs)
        return krylov.KrylovFactor(**kopts)
    if backend == "cholmod" and not linalg.have_cholmod():
        raise ValueError("backend 'cholmod' needs scikit-sparse, which is not installed")
    fopts = {"ordering": options["ordering"]} if "ordering" in options else {}
    return linalg.make_factor(backend, **fopts)


def problem_force_unit(problem):
    """The force unit k a of a problem: its own, or that of the model it restricts."""
    unit = getattr(problem, "force_unit", None)
    return force_unit(problem.model) if unit is None else unit


_RADIUS = Option("radius", positive, None, "first trust radius (units of length)",
                 "automatic: `0.1 a sqrt(n / 3)`, n the number of unknowns")
_MAX_RADIUS = Option("max_radius", positive, None, "largest trust radius (units of length)",
                     "automatic: the larger of 1000 times the first radius and 10 times the "
                     "start's extent")
_SUBPROBLEM = Option("subproblem", one_of(*SUBPROBLEMS), None,
                     "the trust-region subproblem. `\"cg\"`: Steihaug-Toint PCG on the "
                     "current Hessian, preconditioned by the lagged factor of an earlier "
                     "shifted Hessian; `\"exact\"`: a factorisation of the shifted Hessian "
                     "per trial step (with `backend = \"krylov\"`: Steihaug CG with its AMG "
                     "preconditioner)", "`\"cg\"`")
_REFRESH = Option("refresh", integer(1), None,
                  "PCG iterations of a subproblem above which the lagged factor is renewed",
                  "20 on the direct backends")
_CG_ITERATIONS = Option("cg_iterations", integer(1), None,
                        "PCG iterations per trust-region subproblem", "40")
_PRECONDITIONER = Option("preconditioner", one_of(*PRECONDITIONERS), None,
                         "what the lagged factor of the `\"cg\"` subproblem factorises. "
                         "`\"auto\"`: `\"shifted\"` below 10000 unknowns, "
                         "`\"projected-bars\"` from 10000; "
                         "`\"shifted\"`: the Hessian plus the smallest shift of a ladder "
                         "that makes it positive definite; `\"projected\"`: the sum of "
                         "the element Hessians, each projected onto the positive "
                         "semidefinite cone (plus a small shift), so that one soft or "
                         "indefinite region does not shift the whole sheet; "
                         "`\"projected-bars\"`: only the bars projected (in closed form, "
                         "at no cost), the hinges' Hessians kept, plus the ladder's shift "
                         "(benchmarks/RELAX.md)", "`\"auto\"`")
_NEWTON_OPTIONS = (_RADIUS, _MAX_RADIUS, _SUBPROBLEM, _REFRESH, _CG_ITERATIONS,
                   _PRECONDITIONER)

#: Options of the linear-algebra backends, taken by every method that has backends (each
#: applies to one backend and is ignored by the others).
BACKEND_OPTIONS = (
    Option("ordering", one_of(*linalg.ORDERINGS), None,
           "the fill-reducing ordering of the `cholmod` backend's symbolic analysis",
           "`\"default\"`: CHOLMOD's own choice"),
    Option("cg_tol", positive, None, "relative residual of the `krylov` backend's CG solves",
           "the Krylov factor's own"),
    Option("cg_maxiter", integer(1), None, "CG iterations per solve of the `krylov` backend",
           "the Krylov factor's own"),
)


#: The minimisers, by name; the first is the default of :func:`springfem.relax`.
METHODS: dict[str, Method] = {}


def register(m):
    """Add a :class:`Method` to :data:`METHODS` (ValueError if its name is taken)."""
    if m.name in METHODS:
        raise ValueError(f"a method named {m.name!r} exists already")
    METHODS[m.name] = m
    return m


def unregister(name):
    """Remove a method from :data:`METHODS` (one added by :func:`register`)."""
    METHODS.pop(name)


def get_method(name):
    """The :class:`Method` called ``name`` (ValueError naming the known ones)."""
    if name not in METHODS:
        raise ValueError(f"method must be one of {tuple(METHODS)}, got {name!r}")
    return METHODS[name]


class _MaxiterView(Mapping):
    """Method name -> default iteration limit, read off :data:`METHODS`."""

    def __getitem__(self, name):
        return METHODS[name].maxiter

    def __iter__(self):
        return iter(METHODS)

    def __len__(self):
        return len(METHODS)

    def __repr__(self):
        return repr(dict(self))


#: Default iteration limits per method. With its defaults the flow takes 259 steps and
#: Newton iterations in all on examples/shape-puckered.toml (a 7 x 7 puckered sheet relaxed
#: flat, then on the 3 pi / 2 cylinder); with ``scheme = "euler"``, whose steps grow as
#: tol^(-1/2), 2850.
MAXITER = _MaxiterView()

register(Method(
    "newton", _newton, 1000,
    "trust-region Newton: Steihaug-Toint PCG on the current Hessian, preconditioned by the "
    "lagged factor of an earlier shifted Hessian, or the exact shifted-factorisation "
    "subproblem",
    backends=linalg.BACKENDS,
    options=_NEWTON_OPTIONS + (
        Option("escape_saddles", boolean, True,
               "at a stationary point, step off a saddle along its negative curvature; "
               "false accepts any stationary point"),
        Option("multilevel", boolean, None,
               "start from the shape that coarser copies of the sheet relax to (coarsest "
               "first): for prestrained sheets from flat, which otherwise take many "
               "iterations to find their large-scale shape; through `relax` and scenes "
               "only", "`false`"),)))
register(Method(
    "flow", _flow, 20_000,
    "implicit overdamped gradient flow, then Newton in the minimum's basin: the physical "
    "relaxation, for when which minimum is found matters",
    backends=linalg.BACKENDS,
    options=_NEWTON_OPTIONS + (
        Option("scheme", one_of(*SCHEMES), "rodas4",
               "integrator of the flow: `\"rodas4\"`, the L-stable Rosenbrock method of "
               "order 4 with an embedded order-3 error estimate; `\"rodas3\"`, its "
               "order-3 sibling (embedded order 2), two new gradients a step instead "
               "of five, but faithful only at a tighter `tol`, where it costs more; "
               "`\"euler\"`, linearly "
               "implicit Euler steps with step-doubling error control (second order by "
               "extrapolation), slower, kept for comparison"),
        Option("tol", nonnegative, None,
               "local error allowed per flow step, units of a (max-norm); how the "
               "defaults were chosen: benchmarks/FIDELITY.md",
               ", ".join(f"{tol:.0e}".replace("e-0", "e-") + f" with `scheme = \"{name}\"`"
                         for name, tol in SCHEMES.items())),
        Option("rtol", nonnegative, 0.0,
               "relative part of the error allowed per step, times the step's max-norm"),
        Option("basin", positive, 1e-2,
               "hand over to Newton once the Hessian is positive definite and the Newton "
               "step is shorter than this (units of a)"),
        Option("dt", positive, None, "first time step (units of 1/k with unit mobility)",
               "`0.1 / max(abs(diag H))`"),
        Option("extrapolate", boolean, True,
               "with `scheme = \"euler\"`: take the Richardson extrapolation of the "
               "step-doubling pair (second order)"),
        Option("steps", one_of(*STEPS), STEPS[0],
               "how the systems (H + I/dt) dx = -g of its steps are solved. `\"direct\"`: "
               "a factorisation per system; `\"pcg\"`: CG preconditioned by the lagged "
               "factor of an earlier H + I/dt; `\"auto\"`: `\"direct\"` below 1000 "
               "unknowns, `\"pcg\"` from 1000. The Krylov backend takes its own "
               "AMG-preconditioned solves whatever the value"),
    )))
register(Method(
    "lbfgs", _lbfgs, 100_000, "scipy's L-BFGS-B with the analytic gradient",
    options=(Option("maxcor", integer(1), 20, "correction pairs kept"),)))
register(Method(
    "fire", _fire, 1_000_000, "FIRE, the fast inertial relaxation engine (Bitzek et al. 2006)",
    options=(Option("dt", positive, None, "first time step (units of sqrt(m / k))",
                    "`0.1 / sqrt(k_max)`, k_max the Gershgorin bound on the Hessian"),
             Option("dt_max", positive, None, "largest time step (units of sqrt(m / k))",
                    "`10 dt`"))))
register(Method(
    "plbfgs", _plbfgs, 100_000,
    "L-BFGS preconditioned by a lagged factor of the Hessian",
    backends=linalg.BACKENDS,
    options=(Option("maxcor", integer(1), 20, "correction pairs kept"),
             Option("refactor_every", integer(1), 15,
                    "iterations between refactorisations of the preconditioner"),
             Option("maxstep", positive, 0.2,
                    "largest coordinate change of a trial step (units of a)"))))
