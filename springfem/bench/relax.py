"""Relaxation benchmark: every solver/backend on random sheets from the same flat start.

Sheets: ``random(n, n)`` with edge springs (ratio 0.1, rest lengths from the flat reference)
and paper hinges, started flat plus 1e-3 a seeded out-of-plane noise, relaxed to gradient
max-norm 1e-8. Each run is capped in wall time (``--cap`` seconds); a capped run reports the
gradient it reached, and its time ratios are then bounds (shown with ">" or "<").
Each (size, solver) runs in a fresh process so its peak resident memory is its own.

Runs are ``method/backend``; ``newton`` is the default trust-region Newton-CG with the lagged
preconditioner, ``newton-exact`` Newton with the exact shifted-factorisation subproblem;
``flow`` solves its steps by PCG with a lagged factor, ``flow-direct`` factorises each.
Per run: iterations, factorisations (failed rungs of the shift ladders included), linear
solves (applications of a factor, or AMG V-cycles), evaluations (energy and gradient, with
the Hessian assemblies among them), whether the end is a minimum (no Hessian eigenvalue
below -1e-6 k: dense eigenvalues up to 1100 nodes, a Cholesky factorisation of H + 1e-6 k I
above), the wall time split into assembly (energy, gradient and
Hessian evaluations), factorisation, solves and the rest, and the ratio of its time to
L-BFGS, FIRE and newton-exact on the same sheet in the same run (``--runs`` order: those
three should come first for the ratios of the others to be filled in).

Run: ``springfem bench relax [--sizes 10 32 100 316] [--cap 600] [--runs ...]``
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

from springfem.bench import script

RUNS = ["newton-exact/cholmod", "lbfgs", "fire", "newton/cholmod", "newton/krylov",
        "plbfgs/cholmod", "flow/cholmod", "flow-direct/cholmod", "newton/scipy"]
#: Runs whose times are the denominators of the ratio columns.
BASES = {"lbfgs": "vs_lbfgs", "fire": "vs_fire", "newton-exact/cholmod": "vs_exact"}


class _Meter:
    """Wall time and calls of the methods that assemble, factorise and solve."""

    def __init__(self):
        self.time = {"assembly": 0.0, "factor": 0.0, "solve": 0.0}
        self.calls = {"evaluate": 0, "hessian": 0}
        self._depth = 0

    def wrap(self, cls, name, bucket):
        real = getattr(cls, name)
        meter = self

        def timed(obj, *args, **kw):
            if meter._depth:  # nested (a solve inside a solve): counted by the outer call
                return real(obj, *args, **kw)
            meter._depth += 1
            t = time.perf_counter()
            try:
                return real(obj, *args, **kw)
            finally:
                meter.time[bucket] += time.perf_counter() - t
                meter._depth -= 1
                if name == "evaluate":
                    meter.calls["evaluate"] += 1
                    order = args[1] if len(args) > 1 else kw.get("order", 2)
                    meter.calls["hessian"] += order >= 2

        setattr(cls, name, timed)


def _install_meter():
    from springfem import constraints, krylov, linalg

    m = _Meter()
    m.wrap(constraints.Problem, "evaluate", "assembly")
    for cls in (linalg.CholmodFactor, linalg.ScipyFactor, krylov.KrylovFactor):
        m.wrap(cls, "factor", "factor")
        m.wrap(cls, "solve", "solve")
    m.wrap(krylov.KrylovFactor, "precondition", "solve")
    return m


def one(side, run, cap, gtol=1e-8):
    """Relax one sheet with one solver; returns a dict of measurements."""
    import springfem
    from springfem.bench.precision import run_options
    from springfem.starts import flat_start

    meter = _install_meter()
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(side, side, seed=0))
    model = springfem.Model(lat, bending="paper")
    x0 = flat_start(lat, 1e-3, seed=0)
    method, kw = run_options(run)
    t0 = time.perf_counter()

    def stop(_):
        return time.perf_counter() - t0 > cap

    res = springfem.relax(model, x0, method=method, gtol=gtol, callback=stop, **kw)
    total = time.perf_counter() - t0
    t = dict(meter.time)  # before the minimum check below factorises
    lowest = _lowest_eigenvalue(model, res.x) if lat.n_nodes <= 1100 else float("nan")
    minimum = bool(lowest > -NOISE) if lat.n_nodes <= 1100 else _factorises(model, res.x)
    return {"nodes": lat.n_nodes, "run": run, "time_s": total, "nit": int(res.nit),
            "nfactor": int(res.get("nfactor", 0)), "nsolve": int(res.get("nsolve", 0)),
            "nfev": meter.calls["evaluate"], "nhess": meter.calls["hessian"],
            "assembly_s": t["assembly"], "factor_s": t["factor"], "solve_s": t["solve"],
            "rest_s": total - sum(t.values()), "grad_norm": float(res.grad_norm),
            "energy": float(res.energy), "converged": bool(res.converged),
            "capped": res.status == 3, "lowest_eig": lowest, "minimum": minimum,
            "peak_rss_GB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
            "load_1min": os.getloadavg()[0]}


#: Eigenvalues above -NOISE (units of k) count as zero: residual forces of gtol = 1e-8 k a
#: leave compressed springs with negative geometric stiffness of about that size.
NOISE = 1e-6


def _factorises(model, x):
    """Whether H(x) + NOISE I has a Cholesky factor (no eigenvalue below -NOISE)."""
    from springfem import linalg

    try:
        linalg.make_factor(linalg.direct_backend()).factor(model.hessian(x), NOISE)
    except linalg.NotPositiveDefinite:
        return False
    return True


def _lowest_eigenvalue(model, x):
    """Lowest Hessian eigenvalue at x, rigid-body zeros included (dense, small sheets)."""
    import numpy as np

    return float(np.linalg.eigvalsh(model.hessian(x).toarray())[0])


def add_arguments(p):
    """The options of ``springfem bench relax``."""
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 32, 100, 316])
    p.add_argument("--runs", nargs="+", default=RUNS)
    p.add_argument("--cap", type=float, default=600.0, help="wall-time cap per run (s)")
    p.add_argument("--scipy-max", type=int, default=10_000, help="largest N for newton/scipy")
    p.add_argument("--jsonl", help="also append every record to this file")
    p.add_argument("--table", nargs="+", metavar="JSONL",
                   help="only print the table (ratios included) of records saved by --jsonl")
    p.add_argument("--one", nargs=2, help=argparse.SUPPRESS)


def run(args):
    """Print the table, one fresh process per (size, run); returns 0."""
    if args.one:
        print(json.dumps(one(int(args.one[0]), args.one[1], args.cap)))
        return 0
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    if args.table:
        return _table(args.table)
    for side in args.sizes:
        base = {}
        for run in args.runs:
            if "scipy" in run and side * side > args.scipy_max:
                continue
            cmd = [sys.executable, "-m", "springfem.bench.relax", "--one", str(side), run, "--cap",
                   str(args.cap)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode:
                print(f"| {side * side} | {run} | failed: {out.stderr.strip().splitlines()[-1]} |")
                continue
            r = json.loads(out.stdout)
            if run in BASES:
                base[run] = r
            for b, col in BASES.items():
                r[col] = _ratio(r, base.get(b))
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(r) + "\n")
            print("| " + " | ".join(_fmt(r[c]) for c in COLUMNS) + " |", flush=True)
    return 0


COLUMNS = ["nodes", "run", "nit", "nfactor", "nsolve", "nfev", "nhess", "time_s", "assembly_s",
           "factor_s", "solve_s", "rest_s", "grad_norm", "converged", "lowest_eig", "minimum",
           "peak_rss_GB", "load_1min", *BASES.values()]


def _table(paths):
    """Print the records of JSONL files, by size in the order of RUNS, with the ratios."""
    recs = [json.loads(line) for path in paths for line in open(path) if line.strip()]
    order = {r: i for i, r in enumerate(RUNS)}
    recs.sort(key=lambda r: (r["nodes"], order.get(r["run"], len(order))))
    for nodes in sorted({r["nodes"] for r in recs}):
        mine = [r for r in recs if r["nodes"] == nodes]
        base = {r["run"]: r for r in mine if r["run"] in BASES}
        for r in mine:
            for b, col in BASES.items():
                r[col] = _ratio(r, base.get(b))
            print("| " + " | ".join(_fmt(r.get(c, "-")) for c in COLUMNS) + " |")
    return 0


def _ratio(r, b):
    """Time of run r over that of base run b; a bound when either was capped."""
    if b is None:
        return "-"
    q = r["time_s"] / b["time_s"]
    if r["capped"] and b["capped"]:
        return "?"
    return f"{'>' if r['capped'] else '<' if b['capped'] else ''}{q:.3g}"


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


if __name__ == "__main__":  # the fresh process that run() starts for each measurement
    sys.exit(script(sys.modules[__name__]))
