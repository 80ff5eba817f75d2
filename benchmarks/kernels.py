"""Throughput of the element kernels: elements per second of ``evaluate`` at each order.

Run ``python benchmarks/kernels.py [n] [repeats]``. Prints the best of ``repeats`` timings
for a batch of ``n`` random elements (default 100000, the assembly's chunk size), with
fresh output arrays as in real use. Nothing is asserted: timings depend on the machine
and on what else runs on it.
"""

import sys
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


def main(n=100_000, repeats=5):
    rng = np.random.default_rng(0)
    print(f"n = {n} elements, best of {repeats}; elements / second")
    print(f"{'kernel':26s} {'order 0':>12s} {'order 1':>12s} {'order 2':>12s}")
    for name, evaluate in kernels(n, rng).items():
        rates = [n / best_time(partial(evaluate, order), repeats) for order in (0, 1, 2)]
        print(f"{name:26s} " + " ".join(f"{r:12.3g}" for r in rates))


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:3]))
