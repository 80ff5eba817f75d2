"""Scaling of assembly and sparse Cholesky from 1e2 to 1e6 nodes, per CHOLMOD ordering.

``springfem bench scaling [--sizes 10 32 100 316 1000] --out DIR [--timeout S] [--mem-gb G]``

The matrix is the Hessian of a random sheet (``random(n, n)`` with edge springs and paper
hinges, positions perturbed by 1e-2 a), shifted by 2 k so that it is positive definite (what
a Newton or flow step factorises). For each size and each configuration (ordering x
supernodal / simplicial) a fresh process, limited to ``--mem-gb`` of address space and
``--timeout`` seconds, measures:

- ``assembly_s``: one evaluation of E, g and H (best of a few), ``pattern_s``: the one-off
  model set-up (only in the first process of a size; the others reuse the saved matrix),
- ``analyze_s``: CHOLMOD's symbolic analysis (ordering + elimination tree + column counts),
- ``factor_s``: one numerical factorisation (best of a few on small sizes),
- ``solve_s``: one solve with the factor,
- ``nnz_L``, ``flops`` (sum of squared column counts of L, the dominant term of the
  factorisation work), ``peak_rss_GB``, and a hash of the fill-reducing permutation, which
  tells which ordering CHOLMOD's ``default`` picked.

``springfem.solvers.linalg.CholmodFactor`` uses ``ordering="default"`` in supernodal mode. Exponents
``p`` of ``cost ~ N^p`` are fitted over the sizes that completed. For 2-D meshes nested
dissection gives fill O(N log N) and work O(N^1.5) (George 1973).

Outputs: ``scaling.csv``, ``scaling.json``, ``scaling.md`` and ``scaling-*.png`` in DIR.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

import springfem
from springfem.runs import host

__all__ = ["add_arguments", "run", "CONFIGS", "measure_config", "fit_exponent"]

#: (ordering, mode) pairs; natural and simplicial only up to their size limits.
CONFIGS = (("default", "supernodal"), ("amd", "supernodal"), ("metis", "supernodal"),
           ("nesdis", "supernodal"), ("natural", "supernodal"), ("default", "simplicial"),
           ("metis", "simplicial"))
COLUMNS = ("nodes", "unknowns", "ordering", "mode", "status", "pattern_s", "assembly_s",
           "analyze_s", "factor_s", "solve_s", "nnz_A", "nnz_L", "flops", "peak_rss_GB",
           "perm_hash", "picked")
SHIFT = 2.0


def add_arguments(parser):
    """Add the options of ``springfem bench scaling`` to ``parser``."""
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 32, 100, 316, 1000],
                        help="sheet sides n (n x n nodes; default 10 32 100 316 1000)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--orderings", nargs="+", default=None,
                        choices=sorted({c[0] for c in CONFIGS}),
                        help="restrict to these orderings")
    parser.add_argument("--modes", nargs="+", default=["supernodal", "simplicial"],
                        choices=["supernodal", "simplicial"])
    parser.add_argument("--natural-max", type=int, default=10_000,
                        help="largest node count for the natural ordering (default 1e4)")
    parser.add_argument("--simplicial-max", type=int, default=100_000,
                        help="largest node count for simplicial factorisations (default 1e5)")
    parser.add_argument("--timeout", type=float, default=300.0,
                        help="seconds per configuration and size (default 300)")
    parser.add_argument("--mem-gb", type=float, default=10.0,
                        help="address-space limit per process, GB (default 10)")
    parser.add_argument("--cache", default=None,
                        help="folder for the matrices shared between processes "
                             "(default a temporary folder)")
    parser.add_argument("--compare", type=int, nargs="*", default=[],
                        metavar="SIDE",
                        help="also compare the supernodal orderings head to head on these "
                             "sides (one process, factorisations interleaved round-robin, so "
                             "that machine load affects them alike), e.g. --compare 100 316")
    parser.add_argument("--rounds", type=int, default=5,
                        help="rounds of the head-to-head comparison (default 5)")
    parser.add_argument("--append", action="store_true",
                        help="add to the rows of an existing DIR/scaling.json (e.g. the "
                             "largest sizes run later, alone) instead of starting afresh")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    parser.add_argument("--worker", help=argparse.SUPPRESS)


# ------------------------------------------------------------------------------ worker


def _matrix(side, cache):
    """(shifted-Hessian CSC, timings) for a side, assembling it or loading the cached one."""
    path = Path(cache) / f"H-{side}.npz"
    if path.exists():
        return sp.load_npz(path).tocsc(), {}
    t = time.perf_counter()
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(side, side, seed=0))
    model = springfem.Model(lat, bending="paper")
    pattern_s = time.perf_counter() - t
    x = lat.points + 1e-2 * np.random.default_rng(0).standard_normal(lat.points.shape)
    repeat = max(1, min(10, 10**5 // lat.n_nodes))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        H = model.evaluate(x, 2)[2]
        times.append(time.perf_counter() - t)
    H = (H + SHIFT * sp.identity(H.shape[0], format="csr")).tocsc()
    sp.save_npz(path, H, compressed=False)
    return H, {"pattern_s": pattern_s, "assembly_s": min(times)}


def measure_config(side, ordering, mode, cache):
    """Measure one (size, ordering, mode) in this process; returns a dict (see module doc)."""
    from sksparse import cholmod

    H, out = _matrix(side, cache)
    n = H.shape[0]
    nodes = n // 3
    out.update(nodes=nodes, unknowns=n, ordering=ordering, mode=mode, nnz_A=int(H.nnz))
    t = time.perf_counter()
    F = cholmod.analyze(H, mode=mode, ordering_method=ordering)
    out["analyze_s"] = time.perf_counter() - t
    out["perm_hash"] = hashlib.sha1(np.ascontiguousarray(F.P(), dtype=np.int64)).hexdigest()[:12]
    repeat = max(1, min(5, 10**5 // nodes))
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        F.cholesky_inplace(H)
        times.append(time.perf_counter() - t)
    out["factor_s"] = min(times)
    b = np.random.default_rng(1).standard_normal(n)
    t = time.perf_counter()
    xs = F.solve_A(b)
    out["solve_s"] = time.perf_counter() - t
    out["residual"] = float(np.linalg.norm(H @ xs - b) / np.linalg.norm(b))
    out["peak_rss_GB"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6
    try:  # L() converts a supernodal factor in place: after the timings, memory permitting
        L = F.L()
        counts = np.diff(L.indptr).astype(float)
        out["nnz_L"] = int(L.nnz)
        out["flops"] = float(np.sum(counts * counts))
    except (MemoryError, cholmod.CholmodError):
        out["nnz_L"] = out["flops"] = None
    out["status"] = "ok"
    return out


def compare_orderings(side, cache, orderings=("default", "amd", "metis", "nesdis"), rounds=5):
    """Head-to-head supernodal factorisation times of several orderings on one matrix.

    The factorisations are interleaved (round r factorises with every ordering in turn), so
    that a changing machine load affects every ordering alike.

    Returns
    -------
    dict
        ``nodes``, and per ordering ``{"min_s", "median_s", "analyze_s", "nnz_L"}``, plus
        ``ratio_to_default`` (default's min time over each ordering's: > 1 is faster).
    """
    from sksparse import cholmod

    H, _ = _matrix(side, cache)
    factors, out = {}, {"nodes": H.shape[0] // 3, "rounds": rounds}
    for o in orderings:
        t = time.perf_counter()
        factors[o] = cholmod.analyze(H, mode="supernodal", ordering_method=o)
        out[o] = {"analyze_s": time.perf_counter() - t, "times": []}
    for _ in range(rounds):
        for o in orderings:
            t = time.perf_counter()
            factors[o].cholesky_inplace(H)
            out[o]["times"].append(time.perf_counter() - t)
    for o in orderings:
        ts = out[o].pop("times")
        out[o].update(min_s=min(ts), median_s=float(np.median(ts)))
        L = factors[o].L()
        counts = np.diff(L.indptr).astype(float)
        out[o].update(nnz_L=int(L.nnz), flops=float(np.sum(counts * counts)))
        factors[o] = L = None  # L() made a simplicial copy: free it before the next one
    base = out["default"]["min_s"] if "default" in out else None
    out["ratio_to_default"] = {o: base / out[o]["min_s"] for o in orderings} if base else {}
    return out


def compare_table(results):
    """Markdown table of :func:`compare_orderings` results."""
    lines = ["| nodes | ordering | analyze_s | factor min_s | factor median_s | nnz_L | "
             "flops | speed-up vs default (min) | flops ratio default / this |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "error" in r:
            lines.append(f"| {r['nodes']} | - | {r['error']} |")
            continue
        for o, v in r.items():
            if isinstance(v, dict) and "min_s" in v:
                fl = v.get("flops")
                fl0 = r.get("default", {}).get("flops")
                lines.append(f"| {r['nodes']} | {o} | {v['analyze_s']:.3g} | {v['min_s']:.3g} | "
                             f"{v['median_s']:.3g} | {v['nnz_L']} | {format_value(fl)} | "
                             f"{r['ratio_to_default'].get(o, float('nan')):.3g} | "
                             f"{format_value(fl0 / fl if fl and fl0 else None)} |")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------ driver


def _limit(mem_gb):
    def set_limit():
        lim = int(mem_gb * 1e9)
        resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        os.nice(5)
    return set_limit


def _spawn(side, ordering, mode, cache, timeout, mem_gb, rounds=0):
    """Run :func:`measure_config` in a limited subprocess; returns a dict with ``status``."""
    spec = json.dumps({"side": side, "ordering": ordering, "mode": mode, "cache": str(cache),
                       "rounds": rounds})
    cmd = [sys.executable, "-m", "springfem.bench.scaling", "--worker", spec]
    base = {"nodes": side * side, "ordering": ordering, "mode": mode}
    t = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                           preexec_fn=_limit(mem_gb))
    except subprocess.TimeoutExpired:
        return {**base, "status": f"timeout (> {timeout:g} s)"}
    if p.returncode != 0:
        err = (p.stderr.strip().splitlines() or ["?"])[-1]
        kind = "out of memory" if ("Memory" in err or "memory" in err) else "failed"
        return {**base, "status": f"{kind} (< {mem_gb:g} GB): {err[:120]}",
                "wall_s": time.perf_counter() - t}
    return json.loads(p.stdout.strip().splitlines()[-1])


def _configs(args, nodes):
    for ordering, mode in CONFIGS:
        if args.orderings and ordering not in args.orderings:
            continue
        if mode not in args.modes:
            continue
        if ordering == "natural" and nodes > args.natural_max:
            continue
        if mode == "simplicial" and nodes > args.simplicial_max:
            continue
        yield ordering, mode


def fit_exponent(nodes, values):
    """Least-squares slope p of log(value) against log(nodes), or None with < 2 points."""
    pts = [(n, v) for n, v in zip(nodes, values) if v is not None and v > 0]
    if len(pts) < 2:
        return None
    n, v = np.log(np.array(pts, dtype=float)).T
    return float(np.polyfit(n, v, 1)[0])


def _picked(rows):
    """Name the explicit ordering whose permutation equals the default's, per size."""
    for r in rows:
        if r.get("ordering") != "default" or "perm_hash" not in r:
            continue
        same = [o["ordering"] for o in rows if o.get("nodes") == r["nodes"]
                and o.get("ordering") != "default" and o.get("perm_hash") == r["perm_hash"]]
        r["picked"] = "=".join(sorted(set(same))) or "?"


def run(args):
    """``springfem bench scaling``: returns 0 (ok) or 2 (bad input)."""
    if args.worker:
        spec = json.loads(args.worker)
        if spec["mode"] == "compare":
            r = compare_orderings(spec["side"], spec["cache"], rounds=spec["rounds"])
        else:
            r = measure_config(spec["side"], spec["ordering"], spec["mode"], spec["cache"])
        print(json.dumps(r))
        return 0
    if any(s < 2 for s in args.sizes) or args.timeout <= 0 or args.mem_gb <= 0:
        print("springfem: error: --sizes must be >= 2, --timeout and --mem-gb > 0",
              file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = None
    if args.cache is None:
        tmp = tempfile.TemporaryDirectory(prefix="springfem-scaling-")
        cache = Path(tmp.name)
    else:
        cache = Path(args.cache)
        cache.mkdir(parents=True, exist_ok=True)
    rows, compared = [], []
    if args.append and (out / "scaling.json").exists():
        rows = json.loads((out / "scaling.json").read_text())["rows"]
    try:
        for side in args.compare:
            r = _spawn(side, "all", "compare", cache, 4 * args.timeout, args.mem_gb,
                       rounds=args.rounds)
            if r.get("status", "ok") != "ok":
                r["error"] = r["status"]
            r["load_1min"] = os.getloadavg()[0]
            compared.append(r)
            (out / "orderings.md").write_text(compare_table(compared))
            (out / "orderings.json").write_text(json.dumps(compared, indent=1))
            print(compare_table(compared[-1:]), flush=True)
            (cache / f"H-{side}.npz").unlink(missing_ok=True)
        for side in args.sizes:
            for ordering, mode in _configs(args, side * side):
                r = _spawn(side, ordering, mode, cache, args.timeout, args.mem_gb)
                r["load_1min"] = os.getloadavg()[0]
                rows.append(r)
                _picked(rows)
                print(_line(r), flush=True)
                _write(out, rows)
            (cache / f"H-{side}.npz").unlink(missing_ok=True)
    finally:
        if tmp is not None:
            tmp.cleanup()
    _picked(rows)
    _write(out, rows, final=not args.no_plots)
    print(summary(rows))
    return 0


def _line(r):
    keys = ("nodes", "ordering", "mode", "status", "analyze_s", "factor_s", "nnz_L",
            "peak_rss_GB")
    return "  ".join(f"{k}={format_value(r.get(k))}" for k in keys)


def format_value(v):
    """A table cell: ``-`` for None, 3 significant digits for floats, else ``str``."""
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _write(out, rows, final=False):
    with (out / "scaling.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS + ("load_1min",))
        for r in rows:
            w.writerow([format_value(r.get(c)) for c in COLUMNS + ("load_1min",)])
    fits = exponents(rows)
    (out / "scaling.json").write_text(json.dumps({"rows": rows, "exponents": fits}, indent=1))
    (out / "scaling.md").write_text(f"Measured on {host.describe()} (at the time of writing; "
                                    "`load_1min`: at each measurement).\n\n" + summary(rows))
    if final:
        _plots(out, rows)


def exponents(rows):
    """Fitted exponents per configuration: {"ordering/mode": {quantity: p}}."""
    fits = {}
    for ordering, mode in CONFIGS:
        sel = sorted((r for r in rows if r.get("ordering") == ordering
                      and r.get("mode") == mode and r.get("status") == "ok"),
                     key=lambda r: r["nodes"])
        if len(sel) < 2:
            continue
        nodes = [r["nodes"] for r in sel]
        fits[f"{ordering}/{mode}"] = {
            q: fit_exponent(nodes, [r.get(q) for r in sel])
            for q in ("assembly_s", "analyze_s", "factor_s", "solve_s", "nnz_L", "flops",
                      "peak_rss_GB")}
    return fits


def local_exponents(rows, quantities=("factor_s", "nnz_L", "flops")):
    """Slopes of log(cost) against log(N) between consecutive completed sizes, per
    supernodal configuration: {"ordering/mode": [((N0, N1), {quantity: p}), ...]}."""
    out = {}
    for ordering, mode in CONFIGS:
        if mode != "supernodal":
            continue
        sel = sorted((r for r in rows if r.get("ordering") == ordering and r.get("mode") == mode
                      and r.get("status") == "ok"), key=lambda r: r["nodes"])
        pairs = [((a["nodes"], b["nodes"]),
                  {q: fit_exponent([a["nodes"], b["nodes"]], [a.get(q), b.get(q)])
                   for q in quantities}) for a, b in zip(sel, sel[1:])]
        if pairs:
            out[f"{ordering}/{mode}"] = pairs
    return out


def summary(rows):
    """Markdown: the measurement table, then the fitted exponents."""
    cols = ("nodes", "ordering", "mode", "status", "assembly_s", "analyze_s", "factor_s",
            "solve_s", "nnz_L", "nnz_L / (N log2 N)", "flops", "peak_rss_GB", "picked",
            "load_1min")
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            if c == "nnz_L / (N log2 N)":
                v = (r["nnz_L"] / (r["nodes"] * math.log2(r["nodes"]))
                     if r.get("nnz_L") else None)
            else:
                v = r.get(c)
            cells.append(format_value(v))
        lines.append("| " + " | ".join(cells) + " |")
    fits = exponents(rows)
    local = local_exponents(rows)
    if local:
        lines += ["", "Local exponents between consecutive sizes (nested dissection theory: "
                  "nnz_L 1 + 1/ln N, flops 1.5):", "",
                  "| configuration | sizes | factor_s | nnz_L | flops |", "|---|---|---|---|---|"]
        for name, pairs in local.items():
            for (n0, n1), f in pairs:
                lines.append(f"| {name} | {n0} -> {n1} | " + " | ".join(
                    format_value(f[q]) for q in ("factor_s", "nnz_L", "flops")) + " |")
    if fits:
        qs = ("assembly_s", "analyze_s", "factor_s", "solve_s", "nnz_L", "flops", "peak_rss_GB")
        lines += ["", "Fitted exponents p (cost ~ N^p) over the completed sizes:", "",
                  "| configuration | " + " | ".join(qs) + " |", "|" + "---|" * (len(qs) + 1)]
        for name, f in fits.items():
            lines.append(f"| {name} | " + " | ".join(format_value(f[q]) for q in qs) + " |")
    return "\n".join(lines) + "\n"


def _plots(out, rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for q, label in (("factor_s", "numerical factorisation (s)"),
                     ("flops", "factorisation work: sum of squared column counts of L"),
                     ("nnz_L", "nnz(L)"), ("analyze_s", "symbolic analysis (s)")):
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for ordering, mode in CONFIGS:
            sel = sorted((r for r in rows if r.get("ordering") == ordering
                          and r.get("mode") == mode and r.get("status") == "ok"
                          and r.get(q)), key=lambda r: r["nodes"])
            if sel:
                ax.loglog([r["nodes"] for r in sel], [r[q] for r in sel], marker="o",
                          ls="-" if mode == "supernodal" else "--", label=f"{ordering}/{mode}")
        n = np.array(sorted({r["nodes"] for r in rows}), dtype=float)
        ok = [r for r in rows if r.get("status") == "ok" and r.get(q)]
        if ok and len(n) > 1:
            ref = min(ok, key=lambda r: r["nodes"])
            shape = (n * np.log2(n) if q == "nnz_L" else n**1.5 if q in ("factor_s", "flops")
                     else n)
            ax.loglog(n, ref[q] * shape / shape[np.searchsorted(n, ref["nodes"])], "k:",
                      lw=0.8, label={"nnz_L": "N log N", "factor_s": "N^1.5",
                                     "flops": "N^1.5"}.get(q, "N"))
        ax.set_xlabel("nodes N")
        ax.set_ylabel(label)
        ax.grid(True, lw=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(out / f"scaling-{q.removesuffix('_s')}.png", dpi=110)
        plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    parser.set_defaults(out=".")
    # the worker needs only --worker; --out is required for the driver
    ns, _ = parser.parse_known_args(sys.argv[1:] + (["--out", "."] if "--out" not in
                                                    sys.argv else []))
    sys.exit(run(ns))
