"""The k lowest modes of relaxed random sheets by each eigen-solver: time, memory, residuals.

``springfem bench modes [nodes ...] [--k 20] [--methods shift-invert lobpcg] --out DIR
[--timeout S] [--mem-gb G]`` (default sizes 1e3 1e4 1e5 nodes).

The sheet is ``random(n, n, seed=0)`` with paper bending (n the nearest integer to the square
root of the node count), relaxed by Newton (its defaults) from flat plus
1e-2 a of seeded noise to ``gtol = 1e-10`` in a first process of its own; with ``--cache``,
a relaxation that stopped at ``maxiter`` is continued from where it stopped at the next
run. Each method then runs in a fresh process,
limited to ``--mem-gb`` of address space and ``--timeout`` seconds, so that its peak memory is
its own: :func:`springfem.analysis.eigenmodes.eigenmodes` with ``k`` modes, the six rigid
motions projected out, no masses. Each row reports

- ``hessian_s``: the first Hessian evaluation (with the model's one-off pattern set-up),
  ``modes_s``: the whole :func:`eigenmodes` call (largest eigenvalue, rigid motions, the
  solve, residuals), ``peak_rss_GB`` of the process;
- ``n_rigid``, ``n_floppy``, the first and last of the k eigenvalues (units of k);
- ``max_residual``: ``max_j ||H v_j - lambda_j v_j|| / ||H||``, ``||H||`` the largest
  eigenvalue; ``iterations`` (LOBPCG);
- ``rel_diff``: the largest relative difference of the eigenvalues from those of
  shift-invert at the same size (when both ran).

Outputs: ``modes.csv``, ``modes.json`` and ``modes.md`` (the table) in DIR. Linear-algebra
timings depend on the BLAS thread count and on the machine's load (``load_1min`` is
recorded per row).
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import springfem
from springfem.analysis.eigenmodes import eigenmodes
from springfem.bench.scaling import _limit
from springfem.solvers.starts import flat_start

__all__ = ["add_arguments", "run", "sheet", "prepare", "measure", "COLUMNS"]

COLUMNS = ("nodes", "unknowns", "method", "backend", "status", "hessian_s", "modes_s",
           "peak_rss_GB", "n_rigid", "n_floppy", "lambda_first", "lambda_last", "max_residual",
           "iterations", "rel_diff", "load_1min")
METHODS = ("shift-invert", "lobpcg")


def add_arguments(parser):
    """Add the options of ``springfem bench modes`` to ``parser``."""
    parser.add_argument("nodes", nargs="*", type=lambda s: int(float(s)),
                        default=[1_000, 10_000, 100_000],
                        help="sheet sizes in nodes (default 1e3 1e4 1e5)")
    parser.add_argument("--k", type=int, default=20, help="modes per sheet (default 20)")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(METHODS),
                        help="eigen-solvers (default both)")
    parser.add_argument("--out", default=".", help="output folder (default .)")
    parser.add_argument("--timeout", type=float, default=1800.0,
                        help="seconds per process (default 1800)")
    parser.add_argument("--mem-gb", type=float, default=16.0,
                        help="address-space limit per process, GB (default 16)")
    parser.add_argument("--cache", default=None,
                        help="folder that keeps the relaxed sheets (x-N.npy, relax-N.json) and "
                             "reuses those already there (default: a temporary folder)")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)


def _side(nodes):
    """Side of the square sheet of about ``nodes`` nodes."""
    return max(2, int(round(np.sqrt(nodes))))


def sheet(nodes):
    """The benchmark's random sheet with paper bending of about ``nodes`` nodes: (lat, model)."""
    side = _side(nodes)
    lat = springfem.lattices.random(side, side, seed=0)
    return lat, springfem.Model(lat, bending="paper")


def _peak_gb():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6  # KB on Linux


def prepare(nodes, cache, before=None):
    """Relax the sheet of ``nodes`` and save it in ``cache``; returns its numbers.

    ``before``: the numbers of an earlier relaxation of the same sheet that stopped at
    ``maxiter``; this one then starts where it stopped (the state in ``cache``), and the
    numbers returned add up both (``legs`` lists each).
    """
    lat, model = sheet(nodes)
    path = Path(cache) / f"x-{lat.n_nodes}.npy"
    x0 = np.load(path) if before else flat_start(lat, 1e-2, 0)
    t = time.perf_counter()
    res = springfem.relax(model, x0, method="newton", gtol=1e-10)
    np.save(path, res.x)
    legs = [] if not before else (before.get("legs")
                                  or [{"relax_s": before["relax_s"], "nit": before["nit"]}])
    legs = legs + [{"relax_s": time.perf_counter() - t, "nit": int(res.nit)}]
    return {"nodes": lat.n_nodes, "relax_s": sum(g["relax_s"] for g in legs),
            "converged": bool(res.converged), "nit": sum(g["nit"] for g in legs),
            "energy": float(res.energy), "peak_rss_GB": _peak_gb(), "legs": legs}


def measure(nodes, method, k, cache):
    """One eigen-solver on the cached relaxed sheet, in this process; returns a row."""
    lat, model = sheet(nodes)
    x = np.load(Path(cache) / f"x-{lat.n_nodes}.npy")
    t = time.perf_counter()
    model.hessian(x)
    hessian_s = time.perf_counter() - t
    t = time.perf_counter()
    r = eigenmodes(model, x, k=k, method=method)
    modes_s = time.perf_counter() - t
    return {"nodes": lat.n_nodes, "unknowns": r.n_unknowns, "method": r.method,
            "backend": r.backend, "status": "ok", "hessian_s": hessian_s, "modes_s": modes_s,
            "peak_rss_GB": _peak_gb(), "n_rigid": r.n_rigid, "n_floppy": r.n_floppy,
            "lambda_first": float(r.eigenvalues[0]), "lambda_last": float(r.eigenvalues[-1]),
            "max_residual": float(np.max(r.residuals)),
            "iterations": r.iterations if r.method == "lobpcg" else None,
            "eigenvalues": r.eigenvalues.tolist()}


def _prepared(nodes, cache, timeout, mem_gb):
    """The relaxed sheet of ``nodes`` in ``cache``: reused when a finished relaxation left it
    there, else relaxed in a process of its own (and its numbers kept beside it)."""
    n = _side(nodes) ** 2
    record = Path(cache) / f"relax-{n}.json"
    before = None
    if record.exists() and (Path(cache) / f"x-{n}.npy").exists():
        before = json.loads(record.read_text())
        if before.get("converged"):
            return {**before, "reused": True}
    p = _spawn({"job": "prepare", "nodes": nodes, "cache": cache, "before": before}, timeout,
               mem_gb)
    if p.get("status", "ok") == "ok":
        record.write_text(json.dumps(p))
    return p


def _spawn(spec, timeout, mem_gb):
    """Run a worker in a limited subprocess; returns its dict, or one with ``status``."""
    cmd = [sys.executable, "-m", "springfem.bench.modes", "--worker", json.dumps(spec)]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                           preexec_fn=_limit(mem_gb))
    except subprocess.TimeoutExpired:
        return {"status": f"timeout (> {timeout:g} s)"}
    if p.returncode != 0:
        err = (p.stderr.strip().splitlines() or ["?"])[-1]
        kind = "out of memory" if "emory" in err else "failed"
        return {"status": f"{kind} (< {mem_gb:g} GB): {err[:120]}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _rel_diff(rows):
    """Fill ``rel_diff`` against shift-invert at the same size."""
    ref = {r["nodes"]: np.array(r["eigenvalues"]) for r in rows
           if r.get("method") == "shift-invert" and r.get("eigenvalues")}
    for r in rows:
        w, w0 = np.array(r.get("eigenvalues") or []), ref.get(r.get("nodes"))
        if w0 is not None and len(w) == len(w0):
            r["rel_diff"] = float(np.max(np.abs(w - w0) / np.abs(w0)))


def _fmt(v):
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"
    return str(v)


def table(rows, prepared):
    """The Markdown table of the rows, and the relaxations that preceded them."""
    cols = [c for c in COLUMNS if c != "load_1min"] + ["load_1min"]
    lines = ["| " + " | ".join(cols) + " |", "|" + " --- |" * len(cols)]
    lines += ["| " + " | ".join(_fmt(r.get(c)) for c in cols) + " |" for r in rows]
    lines += ["", "| nodes | relax_s | nit | converged | energy | peak_rss_GB |",
              "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {p.get('nodes')} | {_fmt(p.get('relax_s'))} | {p.get('nit')} | "
              f"{p.get('converged')} | {_fmt(p.get('energy'))} | {_fmt(p.get('peak_rss_GB'))} |"
              for p in prepared]
    return "\n".join(lines) + "\n"


def _write(out, rows, prepared):
    with open(out / "modes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    (out / "modes.json").write_text(json.dumps({"rows": rows, "relax": prepared}, indent=1))
    (out / "modes.md").write_text(table(rows, prepared))


def run(args):
    """``springfem bench modes``: returns 0 (ok) or 2 (bad input)."""
    if args.worker:
        spec = json.loads(args.worker)
        if spec["job"] == "prepare":
            print(json.dumps(prepare(spec["nodes"], spec["cache"], spec.get("before"))))
        else:
            print(json.dumps(measure(spec["nodes"], spec["method"], spec["k"], spec["cache"])))
        return 0
    if any(n < 16 for n in args.nodes) or args.k < 1 or args.timeout <= 0 or args.mem_gb <= 0:
        print("springfem: error: nodes must be >= 16, --k >= 1, --timeout and --mem-gb > 0",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, prepared = [], []
    given = getattr(args, "cache", None)
    kept = contextlib.nullcontext(given) if given else \
        tempfile.TemporaryDirectory(prefix="springfem-modes-")
    with kept as cache:
        Path(cache).mkdir(parents=True, exist_ok=True)
        for nodes in args.nodes:
            p = _prepared(nodes, cache, args.timeout, args.mem_gb)
            prepared.append({"nodes": nodes, **p})
            print(f"{nodes} nodes: relaxed in {_fmt(p.get('relax_s'))} s "
                  f"({p.get('status', 'ok')})", flush=True)
            if p.get("status", "ok") != "ok":
                continue
            for method in args.methods:
                spec = {"job": "measure", "nodes": nodes, "method": method, "k": args.k,
                        "cache": cache}
                r = {"nodes": p["nodes"], "method": method, **_spawn(spec, args.timeout,
                                                                     args.mem_gb)}
                r["load_1min"] = os.getloadavg()[0]
                rows.append(r)
                _rel_diff(rows)
                print("  " + ", ".join(f"{c} {_fmt(r.get(c))}" for c in COLUMNS[2:]
                                       if r.get(c) is not None), flush=True)
                _write(out, rows, prepared)
    _write(out, rows, prepared)
    print(table(rows, prepared))
    return 0


if __name__ == "__main__":
    from springfem.bench import script

    sys.exit(script(sys.modules[__name__]))
