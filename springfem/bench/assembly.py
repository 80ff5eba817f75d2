"""Assembly benchmark: E, g, H of random sheets with edge springs and paper hinges.

For each size (about 1e3 ... 1e6 nodes) it reports the one-off set-up (lattice, pattern),
the time and peak traced memory of one evaluation of energy + gradient + Hessian, elements
per second, and the ratio of assembly time to one CHOLMOD numerical factorisation of the
same Hessian (shifted to be positive definite). Each size runs in a fresh process so that
the peak resident memory is its own.

Run: ``springfem bench assembly [--sizes 32 100 316 1000] [--no-factor]``
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
import tracemalloc

import numpy as np

import springfem
from springfem.bench import script
from springfem.bench.scaling import format_value
from springfem.solvers import linalg


def one(side, factor=True, repeat=None):
    """Benchmark one square sheet of ``side`` x ``side`` nodes; returns a dict."""
    t = time.perf_counter()
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(side, side, seed=0))
    t_lattice = time.perf_counter() - t
    t = time.perf_counter()
    model = springfem.Model(lat, bending="paper")
    t_pattern = time.perf_counter() - t
    x = lat.points + 1e-2 * np.random.default_rng(0).standard_normal(lat.points.shape)
    # Best of several runs; small sheets get more so that each size is timed for ~1 s.
    repeat = repeat or max(3, min(50, 10**6 // lat.n_nodes))
    t_eval = min(_timed(lambda: model.evaluate(x, 2)) for _ in range(repeat))
    tracemalloc.start()  # peak memory of one evaluation, timed apart (tracing slows numpy)
    E, g, H = model.evaluate(x, 2)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    t_e1 = min(_timed(lambda: model.evaluate(x, 1)) for _ in range(repeat))
    n_elem = sum(t.n_elem for t in model.terms)
    out = {
        "nodes": lat.n_nodes, "springs": lat.n_springs, "hinges": model.n_hinges,
        "nnz": int(H.nnz), "lattice_s": t_lattice, "pattern_s": t_pattern,
        "eval_s": t_eval, "eval_order1_s": t_e1, "elements_per_s": n_elem / t_eval,
        "peak_traced_GB": peak / 1e9, "csr_GB": (H.data.nbytes + H.indices.nbytes) / 1e9,
    }
    if factor and linalg.have_cholmod():
        f = linalg.CholmodFactor()
        shift = 2.0  # H is indefinite away from a minimum: shift it to time a full factorisation
        t = time.perf_counter()
        f.factor(H, shift)
        out["analyze_plus_factor_s"] = time.perf_counter() - t
        out["factor_s"] = min(_timed(lambda: f.factor(H, shift)) for _ in range(repeat))
        out["assembly_over_factor"] = t_eval / out["factor_s"]
    out["peak_rss_GB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    return out


def _timed(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def add_arguments(p):
    """The options of ``springfem bench assembly``."""
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 100, 316, 1000],
                   help="sheet side lengths (nodes = side^2)")
    p.add_argument("--no-factor", action="store_true", help="skip the CHOLMOD comparison")
    p.add_argument("--one", type=int, help=argparse.SUPPRESS)


def run(args):
    """Print the table, one fresh process per size; returns 0."""
    if args.one:
        print(json.dumps(one(args.one, factor=not args.no_factor)))
        return 0
    cols = ["nodes", "springs", "hinges", "nnz", "pattern_s", "eval_order1_s", "eval_s",
            "elements_per_s", "peak_traced_GB", "peak_rss_GB", "factor_s", "assembly_over_factor"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for side in args.sizes:
        cmd = [sys.executable, "-m", "springfem.bench.assembly", "--one", str(side)]
        cmd += ["--no-factor"] if args.no_factor else []
        res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        print("| " + " | ".join(format_value(res.get(c)) for c in cols) + " |", flush=True)
    return 0


if __name__ == "__main__":  # the fresh process that run() starts for each measurement
    sys.exit(script(sys.modules[__name__]))
