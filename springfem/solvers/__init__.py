"""Minimisers of a model's energy and the linear algebra under them.

:func:`relax` is the one entry point (:mod:`~springfem.solvers.relaxation`). Below it, lowest
first:

- :mod:`~springfem.solvers.threads`: BLAS / OpenMP thread counts for small problems;
- :mod:`~springfem.solvers.result`: :class:`RelaxResult` and the per-iteration history;
- :mod:`~springfem.solvers.linalg`: sparse symmetric factorisations (CHOLMOD, scipy);
- :mod:`~springfem.solvers.spectrum`: the lowest eigenpairs and largest eigenvalue;
- :mod:`~springfem.solvers.modal`: the lowest eigenpairs in the complement of a deflation
  basis (shift-invert, LOBPCG, dense);
- :mod:`~springfem.solvers.steihaug`: the Steihaug-Toint truncated-CG subproblem;
- :mod:`~springfem.solvers.lagged`: a lagged factor as preconditioner, and Newton-CG on it;
- :mod:`~springfem.solvers.krylov`: AMG-preconditioned Krylov solvers for large Hessians;
- :mod:`~springfem.solvers.newton`: the trust-region Newton driver;
- :mod:`~springfem.solvers.flow`: the implicit overdamped gradient flow;
- :mod:`~springfem.solvers.plbfgs`, :mod:`~springfem.solvers.baselines`: preconditioned
  L-BFGS; L-BFGS and FIRE for comparison;
- :mod:`~springfem.solvers.relaxation`: :func:`relax` over all of them;
- :mod:`~springfem.solvers.starts`: starting states (flat plus noise, relaxed flat).
"""

from springfem.solvers import starts
from springfem.solvers.relaxation import (
    GTOL,
    MAXITER,
    METHODS,
    SUBPROBLEMS,
    absolute_gtol,
    force_unit,
    is_problem,
    relax,
)
from springfem.solvers.result import RelaxResult

__all__ = ["relax", "RelaxResult", "METHODS", "MAXITER", "GTOL", "SUBPROBLEMS", "force_unit",
           "absolute_gtol", "is_problem", "starts"]
