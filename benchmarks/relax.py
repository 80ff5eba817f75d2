"""Relaxation benchmark: every solver/backend on random sheets from the same flat start.

Sheets: ``random(n, n)`` with edge springs (ratio 0.1, rest lengths from the flat reference)
and paper hinges, started flat plus 1e-3 a seeded out-of-plane noise, relaxed to gradient
max-norm 1e-8. Each run is capped in wall time (``--cap`` seconds); a capped run reports the
gradient it reached, and its ratio to Newton is then a lower bound (shown as ">").
Each (size, solver) runs in a fresh process so its peak resident memory is its own.

Run: ``python benchmarks/relax.py [--sizes 10 32 100 316] [--cap 600] [--methods ...]``
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

RUNS = ["newton/cholmod", "newton/krylov", "newton/scipy", "flow/cholmod", "lbfgs", "fire"]


def one(side, run, cap, gtol=1e-8):
    """Relax one sheet with one solver; returns a dict of measurements."""
    import springfem
    from springfem.protocols.shape import flat_start

    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(side, side, seed=0))
    model = springfem.Model(lat, bending="paper")
    x0 = flat_start(lat, 1e-3, seed=0)
    method, _, backend = run.partition("/")
    t0 = time.perf_counter()

    def stop(_):
        return time.perf_counter() - t0 > cap

    res = springfem.relax(model, x0, method=method, backend=backend or None, gtol=gtol,
                          callback=stop)
    return {"nodes": lat.n_nodes, "run": run, "time_s": time.perf_counter() - t0,
            "nit": int(res.nit), "nfactor": int(res.nfactor), "grad_norm": float(res.grad_norm),
            "energy": float(res.energy), "converged": bool(res.converged),
            "capped": res.status == 3,
            "peak_rss_GB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 32, 100, 316])
    p.add_argument("--runs", nargs="+", default=RUNS, choices=RUNS)
    p.add_argument("--cap", type=float, default=600.0, help="wall-time cap per run (s)")
    p.add_argument("--scipy-max", type=int, default=10_000, help="largest N for newton/scipy")
    p.add_argument("--jsonl", help="also append every record to this file")
    p.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.one:
        print(json.dumps(one(int(args.one[0]), args.one[1], args.cap)))
        return 0
    cols = ["nodes", "run", "time_s", "nit", "nfactor", "grad_norm", "converged", "peak_rss_GB",
            "vs_newton"]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for side in args.sizes:
        base = None
        for run in args.runs:
            if run == "newton/scipy" and side * side > args.scipy_max:
                continue
            cmd = [sys.executable, __file__, "--one", str(side), run, "--cap", str(args.cap)]
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode:
                print(f"| {side * side} | {run} | failed: {out.stderr.strip().splitlines()[-1]} |")
                continue
            r = json.loads(out.stdout)
            if run == "newton/cholmod" and r["converged"]:
                base = r["time_s"]
            ratio = "-" if base is None else f"{'>' if r['capped'] else ''}{r['time_s'] / base:.3g}"
            r["vs_newton"] = ratio
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(r) + "\n")
            print("| " + " | ".join(_fmt(r[c]) for c in cols) + " |", flush=True)
    return 0


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


if __name__ == "__main__":
    sys.exit(main())
