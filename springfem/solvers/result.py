"""Result objects returned by the relaxation drivers."""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult

__all__ = ["RelaxResult", "History", "COUNTS", "sum_counts"]

#: The counts of a relaxation that a run of several relaxations adds up: iterations,
#: factorisations, solves, and energy, gradient and Hessian evaluations.
COUNTS = ("nit", "nfactor", "nsolve", "nfev", "njev", "nhev")


def sum_counts(*results):
    """The :data:`COUNTS` of several relaxations, summed.

    Parameters
    ----------
    *results : RelaxResult or mapping
        Relaxations (or dicts holding their counts, e.g. the summary of a protocol); a
        count one of them lacks counts 0.

    Returns
    -------
    dict
        ``{"nit": ..., "nfactor": ..., ...}``, ints.

    Examples
    --------
    >>> sum_counts({"nit": 3, "nfev": 5}, {"nit": 4, "nfactor": 1})["nit"]
    7
    """
    return {k: int(sum(int(r.get(k) or 0) for r in results)) for k in COUNTS}


class History:
    """Per-iteration record of a relaxation.

    Columns (all 1-D float arrays of length ``nit + 1`` once frozen):
    ``time`` (s since start), ``energy``, ``grad_norm`` (max-norm),
    ``radius`` (trust radius after the iteration, NaN where not applicable), ``shift``
    (the lambda or 1/dt added to the Hessian diagonal, NaN where not applicable), and for
    trust-region Newton ``rho`` (actual over predicted decrease of the step tried),
    ``inner`` (PCG iterations, or factorisations of the exact subproblem, of that step)
    and ``exit`` (how the subproblem ended: an index into :attr:`EXITS`), NaN elsewhere.
    """

    columns = ("time", "energy", "grad_norm", "radius", "shift", "rho", "inner", "exit")
    #: Names of the subproblem's ways to end, indexed by the ``exit`` column: inside the
    #: region (PCG met its tolerance, or the shift is at its floor), on its boundary,
    #: along negative curvature, at the PCG iteration cap, or a step off a saddle.
    EXITS = ("interior", "boundary", "negative curvature", "iteration cap", "saddle")

    def __init__(self):
        self._rows = []

    def append(self, time, energy, grad_norm, radius=np.nan, shift=np.nan, rho=np.nan,
               inner=np.nan, exit=np.nan):
        """Record one iteration (``exit`` an index into :attr:`EXITS`, or its name)."""
        if isinstance(exit, str):
            exit = self.EXITS.index(exit)
        row = (time, energy, grad_norm, radius, shift, rho, inner, exit)
        self._rows.append(tuple(float(v) for v in row))

    def exits(self):
        """The ``exit`` column as names (None where not applicable), e.g. to count them."""
        return [None if np.isnan(v) else self.EXITS[int(v)] for v in self["exit"]]

    def __len__(self):
        return len(self._rows)

    def __getitem__(self, name):
        j = self.columns.index(name)
        return np.array([r[j] for r in self._rows], dtype=float)

    def as_dict(self):
        """Return the history as a dict of 1-D arrays, one per column."""
        return {c: self[c] for c in self.columns}

    def __repr__(self):
        return f"History({len(self)} rows: {', '.join(self.columns)})"


class RelaxResult(OptimizeResult):
    """Outcome of :func:`springfem.relax`, in the style of scipy's ``OptimizeResult``.

    Attributes
    ----------
    x : ndarray, shape (N, 3)
        Final node positions (constraints applied), in units of length.
    u : ndarray, shape (n,)
        The unknowns at ``x`` (the free coordinates).
    energy, fun : float
        Energy at ``x`` (units of k a^2); ``fun`` is scipy's name for it.
    jac : ndarray, shape (N, 3)
        The gradient dE/dx at ``x`` over all node coordinates (units of k a), held ones
        included (there it is the force the constraint takes up); for a prebuilt problem,
        the gradient over its unknowns, shape (n,). Only in final results, not in the
        intermediate ones a callback sees.
    grad_norm : float
        Max-norm of the gradient over the free coordinates (units of k a).
    nit : int
        Iterations taken.
    nfev, njev, nhev : int
        Evaluations of the energy, of its gradient and of its Hessian that the method made
        (each evaluation gives the energy, so ``nfev >= njev >= nhev``).
    nfactor : int
        Sparse factorisations performed (0 for gradient-only methods), failed ones included.
    nsolve : int
        Solves with a factor (or AMG V-cycles on the Krylov backend) performed.
    converged : bool
        True only if ``grad_norm <= gtol``.
    status : int
        0 converged, 1 max iterations, 2 no progress, 3 stopped by callback, 4 failed,
        5 stationary at a saddle point (negative curvature left after repeated escapes).
    message : str
        Why the run stopped.
    method, backend : str
        What ran.
    history : History
        Per-iteration time, energy, gradient max-norm, trust radius and shift, and for
        Newton each step's rho, inner iterations and exit.
    levels : list of dict
        Only with ``multilevel=True``: per coarse level, coarsest first, its ``nodes``,
        ``nit``, ``nfactor`` and ``converged`` (``nit`` and the other counts of the result
        are those of the sheet itself).
    """

    STATUS_MESSAGES = {
        0: "converged: gradient max-norm <= gtol",
        1: "maximum number of iterations reached",
        2: "no further progress possible",
        3: "stopped by callback",
        4: "failed",
        5: "stationary but not a minimum: negative curvature remains at a saddle point",
    }
