"""How many threads the BLAS and OpenMP libraries under numpy, scipy and CHOLMOD may use.

A process here loads up to three OpenBLAS copies (numpy's, scipy's, and the system one under
CHOLMOD) and CHOLMOD's OpenMP runtime, each starting one thread per core. On small problems
those threads only cost, and on a busy machine they cost a great deal. A 32 x 32 random
sheet relaxed by newton/cholmod on a 2-core machine, before Newton's backtracking (same 168
iterations and result each time; ``SPRINGFEM_BLAS_THREADS=n springfem bench relax --sizes 32
--runs newton/cholmod``): 7.95 s on one thread and 8.64 s on two at load 4.5; 21.8 s and
154.8 s with a test suite running alongside. :func:`relax
<springfem.relax>` therefore runs problems below :data:`THREADED_MIN_UNKNOWNS` unknowns on
one thread; ``SPRINGFEM_BLAS_THREADS=n`` sets the count for every problem size instead.

Uses threadpoolctl, which finds every loaded BLAS/OpenMP library and restores its setting.
"""

from __future__ import annotations

import contextlib
import os

from threadpoolctl import threadpool_limits

__all__ = ["THREADED_MIN_UNKNOWNS", "threads_for", "blas_threads", "limit_blas_threads"]

#: Problems with at least this many unknowns keep the libraries' own thread count.
THREADED_MIN_UNKNOWNS = 300_000


def threads_for(n_unknowns):
    """Threads for a problem of ``n_unknowns``: an int, or None for the libraries' default."""
    env = os.environ.get("SPRINGFEM_BLAS_THREADS")
    if env:
        try:
            n = int(env)
        except ValueError:
            raise ValueError(f"SPRINGFEM_BLAS_THREADS must be a positive integer, got "
                             f"{env!r}") from None
        if n < 1:
            raise ValueError(f"SPRINGFEM_BLAS_THREADS must be a positive integer, got {env!r}")
        return n
    return 1 if n_unknowns < THREADED_MIN_UNKNOWNS else None


@contextlib.contextmanager
def blas_threads(n=1):
    """Context manager: BLAS and OpenMP libraries on ``n`` threads (None: unchanged)."""
    if n is None:
        yield
        return
    with threadpool_limits(limits=int(n)):
        yield


def limit_blas_threads(n=1):
    """Set the BLAS and OpenMP libraries to ``n`` threads for good (e.g. in a worker process)."""
    threadpool_limits(limits=int(n))
