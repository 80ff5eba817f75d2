"""The record every minimiser keeps: its history, its callback and its result.

One :class:`Recorder` per run builds every :class:`~springfem.solvers.result.RelaxResult`,
intermediate (for the callback) and final, with the same fields whatever the method, and
applies one rule to the callback: it stops the run (status 3) by returning a true value or
by raising :class:`StopIteration`, as scipy's ``minimize`` callbacks do.
:class:`GradientRun` adds what the gradient-only methods share (checked evaluations and
accepted iterates). Every solver first wraps its problem with :func:`counted`, so the
energy, gradient and Hessian evaluations it makes are counted (``nfev``, ``njev``,
``nhev`` of every result) whatever the problem.

Examples
--------
>>> import numpy as np
>>> class Bowl:
...     n = 2
...     def evaluate(self, u, order):
...         return 0.5 * (u @ u), u.copy(), None
...     def full(self, u):
...         return np.array([[u[0], u[1], 0.0]])
>>> rec = Recorder(Bowl(), "toy", "none", gtol_abs=1e-8, callback=lambda r: r.nit >= 2)
>>> u = np.ones(2)
>>> rec.start(1.0, 1.0)
>>> [rec.stop_requested(u, 1.0, 1.0, nit) for nit in (1, 2)]
[False, True]
>>> res = rec.result(u, 1.0, 1.0, 2, 3)
>>> res.status, res.message, res.converged, res.method
(3, 'stopped by callback', False, 'toy')
>>> bowl = counted(Bowl())
>>> _ = bowl.evaluate(u, 0), bowl.evaluate(u, 1)
>>> bowl.counts()
{'nfev': 2, 'njev': 1, 'nhev': 0}
"""

from __future__ import annotations

import time

import numpy as np

from springfem.solvers.result import History, RelaxResult

__all__ = ["Recorder", "GradientRun", "NonFinite", "Halt", "maxnorm", "Counted", "counted"]


def maxnorm(g):
    """Max-norm of a gradient (0 for an empty one)."""
    return float(np.max(np.abs(g), initial=0.0))


class Counted:
    """A problem whose evaluations are counted; every other attribute is the problem's.

    Parameters
    ----------
    problem : object
        With ``evaluate(u, order) -> (E, g, H)``.

    Attributes
    ----------
    nfev, njev, nhev : int
        Calls of ``evaluate`` (each gives the energy), those with ``order >= 1`` (the
        gradient too) and those with ``order >= 2`` (the Hessian too).
    """

    def __init__(self, problem):
        self.problem = problem
        self.nfev = self.njev = self.nhev = 0
        self._last = None  # (u, g) of the last evaluation with a gradient

    def __getattr__(self, name):
        if name == "problem":  # not set yet (e.g. while copying): no recursion
            raise AttributeError(name)
        return getattr(self.problem, name)

    def evaluate(self, u, order=2):
        """The problem's ``evaluate(u, order)``, counted."""
        out = self.problem.evaluate(u, order)
        self.nfev += 1
        self.njev += order >= 1
        self.nhev += order >= 2
        if order >= 1:
            self._last = (np.array(u, dtype=float), out[1])
        return out

    def counts(self):
        """``{"nfev": ..., "njev": ..., "nhev": ...}`` so far."""
        return {"nfev": self.nfev, "njev": self.njev, "nhev": self.nhev}

    def jac(self, u):
        """The gradient at ``u`` a result reports (not counted: no solver asked for it).

        A problem with ``full_gradient(u)``
        (:meth:`springfem.energy.problem.Problem.full_gradient`) gives dE/dx over all node
        coordinates, shape (N, 3); any other gives the gradient over its unknowns, shape
        (n,). Either comes from the last evaluation when it was at ``u`` (no extra cost).
        """
        full = getattr(self.problem, "full_gradient", None)
        if full is not None:
            return full(u)
        if self._last is not None and np.array_equal(self._last[0], u):
            return np.array(self._last[1], dtype=float)
        return np.asarray(self.problem.evaluate(u, 1)[1], dtype=float)


def counted(problem):
    """``problem`` wrapped in :class:`Counted`, or itself if it is counted already (a run
    inside a run, as the flow's Newton phase, adds to the same counts)."""
    return problem if isinstance(problem, Counted) else Counted(problem)


class Recorder:
    """History, callback and results of one run.

    Parameters
    ----------
    problem : object
        With ``full(u)``: the node positions (N, 3) of the unknowns ``u`` (n,). When it is
        :class:`Counted` (as every solver makes it), results carry its counts and final
        ones its gradient ``jac``.
    method, backend : str
        What runs, recorded in every result.
    gtol_abs : float
        The absolute gradient max-norm the run stops at (energy / length).
    callback : callable, optional
        ``callback(intermediate_result)`` after every iteration.
    counts : callable, optional
        ``counts() -> (nfactor, nsolve)``: the factorisations and solves so far (0, 0 by
        default, for gradient-only methods).
    history : History, optional
        A history to append to (a new one by default).
    """

    def __init__(self, problem, method, backend, gtol_abs, callback=None, counts=None,
                 history=None):
        self.problem, self.method, self.backend = problem, method, backend
        self.gtol_abs, self.callback, self.counts = gtol_abs, callback, counts
        self.history = History() if history is None else history
        self.t0 = time.perf_counter()

    def start(self, E, gn, radius=np.nan, shift=np.nan):
        """Record the starting point (row 0, time 0)."""
        self.history.append(0.0, E, gn, radius, shift)

    def row(self, E, gn, radius=np.nan, shift=np.nan, **step):
        """Record one iteration, timed from the start of the run; ``step`` the columns
        ``rho``, ``inner`` and ``exit`` of :class:`~springfem.solvers.result.History`."""
        self.history.append(self.elapsed(), E, gn, radius, shift, **step)

    def elapsed(self):
        """Seconds since the recorder was made."""
        return time.perf_counter() - self.t0

    def stop_requested(self, u, E, gn, nit, **extra):
        """Show the callback the state after iteration ``nit``; True if it asks to stop."""
        if self.callback is None:
            return False
        try:
            return bool(self.callback(self.result(np.array(u, dtype=float), E, gn, nit, None,
                                                  **extra)))
        except StopIteration:
            return True

    def result(self, u, E, gn, nit, status, detail="", **extra):
        """The :class:`RelaxResult` at ``u``; ``status`` None for an intermediate one.

        ``converged`` and ``success`` are ``status == 0``; ``detail`` is appended to the
        status message in parentheses; ``extra`` adds fields (e.g. ``nflow``). ``fun`` is
        the energy; with a :class:`Counted` problem ``nfev``, ``njev`` and ``nhev`` are its
        counts and a final result (``status`` not None) has ``jac``, the gradient at ``u``.
        """
        nfactor, nsolve = (0, 0) if self.counts is None else self.counts()
        if status is None:
            message = "running"
        else:
            message = RelaxResult.STATUS_MESSAGES[status] + (f" ({detail})" if detail else "")
        res = RelaxResult(x=self.problem.full(u), u=u, energy=float(E), grad_norm=float(gn),
                          nit=nit, nfactor=int(nfactor), nsolve=int(nsolve),
                          converged=status == 0, status=status, message=message,
                          success=status == 0, method=self.method, backend=self.backend,
                          history=self.history, fun=float(E))
        if isinstance(self.problem, Counted):
            res.update(self.problem.counts())
            if status is not None:
                res["jac"] = self.problem.jac(u)
        res.update(extra)
        return res


class NonFinite(Exception):
    """The energy or gradient became non-finite at a trial point."""


class Halt(Exception):
    """The callback asked to stop."""


class GradientRun:
    """A gradient-only run: checked evaluations, accepted iterates and the result.

    Parameters
    ----------
    problem : object
        ``n``, ``evaluate(u, order) -> (E, g, H)`` and ``full(u)``.
    u0 : array_like, shape (n,)
        The start; it and the energy and gradient there must be finite (ValueError).
    recorder : Recorder
    """

    def __init__(self, problem, u0, recorder):
        self.problem, self.recorder = problem, recorder
        u = np.array(u0, dtype=np.float64)
        if u.shape != (problem.n,):
            raise ValueError(f"u0 has shape {u.shape}, expected ({problem.n},)")
        if not np.all(np.isfinite(u)):
            raise ValueError("u0 contains non-finite values")
        try:
            E, g = self.evaluate(u)
        except NonFinite as err:
            raise ValueError(f"{err} at the starting point u0") from None
        self.u, self.E, self.g = u, E, g  # last accepted state
        self.nit = 0
        recorder.start(E, maxnorm(g))

    def evaluate(self, u):
        """Return ``(E, g)`` at ``u``, raising `NonFinite` if either is not finite."""
        E, g, _ = self.problem.evaluate(u, 1)
        E, g = float(E), np.asarray(g, dtype=np.float64)
        if not np.isfinite(E):
            raise NonFinite(f"energy is non-finite ({E})")
        if not np.all(np.isfinite(g)):
            raise NonFinite("gradient is non-finite")
        return E, g

    def accept(self, u, E, g):
        """Record iteration ``nit + 1`` at ``(u, E, g)``; raise `Halt` if the callback says so."""
        self.u, self.E, self.g = np.array(u, dtype=np.float64), E, g
        self.nit += 1
        gn = maxnorm(g)
        self.recorder.row(E, gn)
        if self.recorder.stop_requested(self.u, E, gn, self.nit):
            raise Halt

    def result(self, status, detail=""):
        """The result at the last accepted state (status 0 whenever it is converged)."""
        gn = maxnorm(self.g)
        if gn <= self.recorder.gtol_abs:
            status, detail = 0, ""
        return self.recorder.result(self.u, self.E, gn, self.nit, status, detail)
