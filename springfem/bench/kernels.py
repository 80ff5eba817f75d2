"""Throughput of the element kernels: elements per second of ``evaluate`` at each order.

Run ``springfem bench kernels [--n N] [--repeats R]``. Prints the best of ``repeats`` timings
for a batch of ``n`` random elements (default 100000, the assembly's chunk size), with
fresh output arrays as in real use. Nothing is asserted: timings depend on the machine
and on what else runs on it.
"""

import time
from functools import partial

import numpy as np

from springfem.elements import bars, hinges


def best_time(f, repeats):
    """Smallest wall time of ``repeats`` calls of f, after one warm-up call."""
    f()
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - start)
    return best


def kernels(n, rng):
    """name -> evaluate(order) over a random batch of n elements."""
    x_bar = rng.normal(size=(n, 2, 3))
    k, l = rng.uniform(0.5, 2, n), rng.uniform(0.5, 2, n)
    # Hinges from a jittered flat sheet: realistic shapes, never degenerate.
    flat = np.array([[0.5, -0.866, 0], [0, 0, 0], [1, 0, 0], [0.5, 0.866, 0]])
    x_hinge = flat + 0.1 * rng.normal(size=(n, 4, 3))
    C, theta0 = rng.uniform(0.5, 2, n), rng.uniform(-1, 1, n)
    return {
        "bars.evaluate": lambda order: bars.evaluate(x_bar, k, l, order=order),
        "hinges.paper_evaluate": lambda order: hinges.paper_evaluate(x_hinge, C, order=order),
        "hinges.dihedral_evaluate": lambda order: hinges.dihedral_evaluate(
            x_hinge, k, theta0, order=order
        ),
    }


def add_arguments(p):
    """The options of ``springfem bench kernels``."""
    p.add_argument("--n", type=int, default=100_000, help="elements per batch")
    p.add_argument("--repeats", type=int, default=5, help="timings per kernel (the best is kept)")


def run(args):
    """Print elements per second of every kernel at each order; returns 0."""
    n, repeats = args.n, args.repeats
    rng = np.random.default_rng(0)
    print(f"n = {n} elements, best of {repeats}; elements / second")
    print(f"{'kernel':26s} {'order 0':>12s} {'order 1':>12s} {'order 2':>12s}")
    for name, evaluate in kernels(n, rng).items():
        rates = [n / best_time(partial(evaluate, order), repeats) for order in (0, 1, 2)]
        print(f"{name:26s} " + " ".join(f"{r:12.3g}" for r in rates))
    return 0
