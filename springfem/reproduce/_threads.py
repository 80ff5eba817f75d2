"""Limit the threads of every OpenBLAS loaded in this process (numpy's, scipy's, the system's).

The sheets of the study are small (at most a few hundred nodes): BLAS threads only cost
there, and on a loaded machine they cost a lot. Measured on this project's 2-core machine
under load 7-9: one L-BFGS shaping run of a random 8 x 8 sheet took 57.7 s with OpenBLAS's
default threads and 3.7 s with one thread (same iterations, same result). Environment
variables such as ``OPENBLAS_NUM_THREADS`` act only before numpy is imported, so this calls
each library's ``*_set_num_threads`` through ctypes, as threadpoolctl does.
"""

from __future__ import annotations

import contextlib
import ctypes

__all__ = ["limit_blas_threads", "blas_threads"]

_PREFIXES = ("openblas_", "scipy_openblas_")
_SUFFIXES = ("", "64_")


def _loaded_openblas():
    try:
        with open("/proc/self/maps") as f:
            paths = {line.split()[-1] for line in f if len(line.split()) >= 6}
    except OSError:  # not Linux: leave the libraries alone
        return []
    return sorted(p for p in paths if "openblas" in p.lower() or "libblas" in p.lower())


def _libraries():
    """(path, setter, getter) of every loaded OpenBLAS."""
    out = []
    for path in _loaded_openblas():
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for pre in _PREFIXES:
            for suf in _SUFFIXES:
                set_, get = (getattr(lib, f"{pre}{op}_num_threads{suf}", None)
                             for op in ("set", "get"))
                if set_ is not None and get is not None:
                    out.append((path, set_, get))
                    break
            else:
                continue
            break
    return out


def limit_blas_threads(n=1):
    """Set the thread count of every loaded OpenBLAS to ``n``.

    Parameters
    ----------
    n : int
        Threads per library (>= 1).

    Returns
    -------
    dict
        Path -> previous thread count of each library changed (empty where none is found,
        e.g. not on Linux).
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    libs = _libraries()
    previous = {path: int(get()) for path, _, get in libs}  # all read before any is set:
    for _, set_, _ in libs:  # some paths are the same library loaded under two names
        set_(ctypes.c_int(int(n)))
    return previous


@contextlib.contextmanager
def blas_threads(n=1):
    """Context manager: every loaded OpenBLAS on ``n`` threads, restored on exit."""
    previous = limit_blas_threads(n)
    try:
        yield previous
    finally:
        for path, set_, _ in reversed(_libraries()):
            if path in previous:
                set_(ctypes.c_int(previous[path]))
