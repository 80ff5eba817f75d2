"""Relaxation benchmark: every solver/backend on random sheets from the same flat start.

Sheets: ``random(n, n)`` with edge springs (ratio 0.1, rest lengths from the flat reference)
and paper hinges, started flat plus 1e-3 a seeded out-of-plane noise, relaxed to gradient
max-norm 1e-8. Each run is capped in wall time (``--cap`` seconds); a capped run reports the
gradient it reached, and its time ratios are then bounds (shown with ">" or "<").
Each (size, solver) runs in a fresh process so its peak resident memory is its own.

Runs are ``method/backend``; ``newton`` is the default trust-region Newton-CG with the lagged
preconditioner, ``newton-exact`` Newton with the exact shifted-factorisation subproblem,
``newton-projected`` Newton-CG whose lagged factor is of the projected-element Hessian
(``preconditioner="projected"``), ``newton-projected-bars`` of the Hessian with only its
bars projected (``"projected-bars"``);
``flow`` solves its steps by PCG with a lagged factor, ``flow-direct`` factorises each;
``flow-euler`` is the flow with ``scheme="euler"`` (linearly implicit Euler steps),
``flow-rodas3`` with ``scheme="rodas3"``.
Per run: iterations, factorisations (failed rungs of the shift ladders included), linear
solves (applications of a factor, or AMG V-cycles), evaluations (energy and gradient, with
the Hessian assemblies among them), whether the end is a minimum (no Hessian eigenvalue
below -1e-6 k: dense eigenvalues up to 1100 nodes, a Cholesky factorisation of H + 1e-6 k I
up to 2e5 nodes, not checked above), the wall time split into assembly (energy, gradient and
Hessian evaluations), projection (the projected-element Hessians of ``newton-projected*``),
factorisation, solves and the rest, and the ratio of its time to
L-BFGS, FIRE and newton-exact on the same sheet in the same run.

``--workers N`` runs N measurements at once (each in its own process, on one assembly and
one BLAS thread: ``SPRINGFEM_THREADS=1`` and ``SPRINGFEM_BLAS_THREADS=1`` unless set), in the
order sizes x runs as processes free up; each record keeps that N (``workers``), since its
times were measured alongside up to N - 1 other runs. Rows are printed as runs end, with
the ratios to the base runs already done; the whole table follows at the end, in the order
of :data:`RUNS` with every ratio.
``--only SIZE=RUN,RUN,...`` runs only those runs at side length SIZE, ``--cap-at
SIZE=SECONDS`` caps them differently, ``--cap-at SIZE/RUN=SECONDS`` one run of that size;
``--table`` prints the table of saved records.

Run: ``springfem bench relax [--sizes 10 32 100 316] [--cap 600] [--runs ...] [--workers N]
[--only SIZE=RUN,...] [--cap-at SIZE[/RUN]=SECONDS] [--jsonl FILE] [--table FILE ...]``
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import os
import resource
import subprocess
import sys
import time

import numpy as np

import springfem
from springfem.bench import script
from springfem.bench.precision import run_options
from springfem.energy import problem
from springfem.solvers import krylov, linalg
from springfem.solvers.relaxation import METHODS
from springfem.solvers.starts import flat_start

RUNS = ["newton-exact/cholmod", "lbfgs", "fire", "newton/cholmod", "newton-projected/cholmod",
        "newton-projected-bars/cholmod", "newton/krylov",
        "plbfgs/cholmod", "flow/cholmod", "flow-direct/cholmod", "flow-euler/cholmod",
        "flow-rodas3/cholmod", "newton/scipy"]
#: Runs whose times are the denominators of the ratio columns.
BASES = {"lbfgs": "vs_lbfgs", "fire": "vs_fire", "newton-exact/cholmod": "vs_exact"}


class _Meter:
    """Wall time and calls of the methods that assemble, factorise and solve."""

    def __init__(self):
        self.time = {"assembly": 0.0, "projection": 0.0, "factor": 0.0, "solve": 0.0}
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
    m = _Meter()
    m.wrap(problem.Problem, "evaluate", "assembly")
    m.wrap(problem.Problem, "projected_hessian", "projection")
    for cls in (linalg.CholmodFactor, linalg.ScipyFactor, krylov.KrylovFactor):
        m.wrap(cls, "factor", "factor")
        m.wrap(cls, "solve", "solve")
    m.wrap(krylov.KrylovFactor, "precondition", "solve")
    return m


def one(side, run, cap, gtol=1e-8):
    """Relax one sheet with one solver; returns a dict of measurements."""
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
    if lat.n_nodes <= 1100:
        minimum = bool(lowest > -NOISE)
    elif lat.n_nodes <= CHECK_MAX_NODES:
        minimum = factorises(model, res.x)
    else:  # a factorisation of 1e6 nodes takes minutes and 15 GB: not checked
        minimum = None
    return {"nodes": lat.n_nodes, "run": run, "time_s": total, "nit": int(res.nit),
            "nfactor": int(res.get("nfactor", 0)), "nsolve": int(res.get("nsolve", 0)),
            "nfev": meter.calls["evaluate"], "nhess": meter.calls["hessian"],
            "assembly_s": t["assembly"], "projection_s": t["projection"],
            "factor_s": t["factor"], "solve_s": t["solve"],
            "rest_s": total - sum(t.values()), "grad_norm": float(res.grad_norm),
            "energy": float(res.energy), "converged": bool(res.converged),
            "capped": res.status == 3, "lowest_eig": lowest, "minimum": minimum,
            "peak_rss_GB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
            "load_1min": os.getloadavg()[0]}


#: Eigenvalues above -NOISE (units of k) count as zero: residual forces of gtol = 1e-8 k a
#: leave compressed springs with negative geometric stiffness of about that size.
NOISE = 1e-6


#: Largest sheet (nodes) whose end point is checked for a minimum.
CHECK_MAX_NODES = 200_000


def factorises(model, x):
    """Whether H(x) + NOISE I has a Cholesky factor (no eigenvalue below -NOISE)."""
    try:
        linalg.make_factor(linalg.direct_backend()).factor(model.hessian(x), NOISE)
    except linalg.NotPositiveDefinite:
        return False
    return True


def _lowest_eigenvalue(model, x):
    """Lowest Hessian eigenvalue at x, rigid-body zeros included (dense, small sheets)."""
    return float(np.linalg.eigvalsh(model.hessian(x).toarray())[0])


def add_arguments(p):
    """The options of ``springfem bench relax``."""
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 32, 100, 316])
    p.add_argument("--runs", type=_run_name, nargs="+", default=RUNS)
    p.add_argument("--cap", type=_seconds, default=600.0, help="wall-time cap per run (s)")
    p.add_argument("--only", type=_only, action="append", metavar="SIZE=RUN,RUN,...",
                   help="at side length SIZE (one of --sizes) run only these runs (repeatable)")
    p.add_argument("--cap-at", type=_cap_at, action="append", metavar="SIZE[/RUN]=SECONDS",
                   help="wall-time cap of the runs at side length SIZE, or of one run there "
                        "(repeatable)")
    p.add_argument("--workers", type=_positive_int, default=1,
                   help="measurements run at once, each in its own process (default 1)")
    p.add_argument("--scipy-max", type=int, default=10_000, help="largest N for newton/scipy")
    p.add_argument("--jsonl", help="also append every record to this file")
    p.add_argument("--table", nargs="+", metavar="JSONL",
                   help="only print the table (ratios included) of records saved by --jsonl")
    p.add_argument("--one", nargs=2, help=argparse.SUPPRESS)


def _run_name(text):
    """argparse type: a run ``method[-exact|-direct][/backend]`` that :func:`one` can run."""
    method, kw = run_options(text)
    backend = kw.get("backend")
    if method not in METHODS:
        why = f"unknown method {method!r} (one of {', '.join(METHODS)})"
    elif backend is not None and (method in ("lbfgs", "fire") or backend not in linalg.BACKENDS):
        why = (f"{method} takes no backend" if method in ("lbfgs", "fire") else
               f"unknown backend {backend!r} (one of {', '.join(linalg.BACKENDS)})")
    elif ("subproblem" in kw or "preconditioner" in kw) and method not in ("newton", "flow"):
        why = (f"'-{'exact' if 'subproblem' in kw else 'projected'}' applies only to newton "
               "and flow")
    elif ("steps" in kw or "scheme" in kw) and method != "flow":
        why = f"'-{kw.get('steps') or kw.get('scheme')}' applies only to flow"
    else:
        return text
    raise argparse.ArgumentTypeError(f"run {text!r}: {why}; runs are such as "
                                     f"{', '.join(RUNS[:4])}")


def _positive_int(text):
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return n


def _seconds(text):
    try:
        t = float(text)
    except ValueError:
        t = float("nan")
    if not t > 0 or t == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}")
    return t


def _size_eq(text, what):
    """``(side, value text)`` of ``SIZE=value``."""
    side, eq, value = text.partition("=")
    try:
        n = int(side)
    except ValueError:
        n = 0
    if not eq or n < 1 or not value:
        raise argparse.ArgumentTypeError(f"expected SIZE={what} with SIZE a side length as in "
                                         f"--sizes, got {text!r}")
    return n, value


def _only(text):
    """argparse type of ``--only SIZE=RUN,RUN,...``: ``(side, [run, ...])``."""
    side, value = _size_eq(text, "RUN,RUN,...")
    return side, [_run_name(run) for run in value.split(",")]


def _cap_at(text):
    """argparse type of ``--cap-at SIZE=SECONDS`` or ``SIZE/RUN=SECONDS``:
    ``((side, run or None), seconds)``."""
    key, eq, value = text.partition("=")
    size, _, run = key.partition("/")
    side, value = _size_eq(f"{size}{eq}{value}", "SECONDS or SIZE/RUN=SECONDS")
    try:
        return (side, _run_name(run) if run else None), _seconds(value)
    except argparse.ArgumentTypeError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None


def _jobs(args):
    """``(side, run, cap)`` of every measurement, sizes x runs in the order given."""
    only, caps = {}, dict(args.cap_at or [])
    for side, runs in args.only or []:
        only.setdefault(side, []).extend(runs)
    for side in (*only, *(side for side, _ in caps)):
        if side not in args.sizes:
            flag = "--only" if side in only else "--cap-at"
            raise ValueError(f"{flag} {side}=...: size {side} is not one of --sizes "
                             f"({' '.join(map(str, args.sizes))})")
    return [(side, run, caps.get((side, run), caps.get((side, None), args.cap)))
            for side in args.sizes
            for run in only.get(side, args.runs)
            if not ("scipy" in run and side * side > args.scipy_max)]


def _measure(side, run, cap, workers):
    """One measurement in a fresh process: its record, or the last line of its error."""
    cmd = [sys.executable, "-m", "springfem.bench.relax", "--one", str(side), run, "--cap",
           str(cap)]
    env = dict(os.environ)
    if workers > 1:  # one assembly and BLAS thread per process, unless the caller set them
        env.setdefault("SPRINGFEM_THREADS", "1")
        env.setdefault("SPRINGFEM_BLAS_THREADS", "1")
    out = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if out.returncode:
        lines = out.stderr.strip().splitlines() or [f"exit status {out.returncode}"]
        return f"| {side * side} | {run} | failed: {lines[-1]} |"
    return {**json.loads(out.stdout), "workers": workers}


def run(args):
    """Print the table, one fresh process per (size, run), ``--workers`` at once.

    Returns 0, or 1 when a run failed (its process ended without a record: an error, a
    timeout or the memory limit), so that a benchmark where every run failed is no success.

    Each row is printed (and appended to ``--jsonl``) as its run ends, with the ratios to
    the base runs of its size that ended before it; the whole table follows, in the order
    of :data:`RUNS` with every ratio.
    """
    if args.one:
        print(json.dumps(one(int(args.one[0]), args.one[1], args.cap)))
        return 0
    if args.table:
        _print_table(_read(args.table))
        return 0
    try:
        jobs = _jobs(args)
    except ValueError as err:
        print(f"springfem: error: {err}", file=sys.stderr)
        return 2
    _print_table([])
    records, bases, failed = [], {}, 0
    with concurrent.futures.ThreadPoolExecutor(args.workers) as pool:
        futures = [pool.submit(_measure, *job, args.workers) for job in jobs]
        for future in concurrent.futures.as_completed(futures):
            r = future.result()
            if isinstance(r, str):
                print(r, flush=True)
                failed += 1
                continue
            base = bases.setdefault(r["nodes"], {})
            if r["run"] in BASES:
                base[r["run"]] = r
            r.update(_ratios(r, base))
            records.append(r)
            if args.jsonl:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(r) + "\n")
            print(_row(r), flush=True)
    print()
    _print_table(records)
    return 1 if failed else 0


COLUMNS = ["nodes", "run", "nit", "nfactor", "nsolve", "nfev", "nhess", "time_s", "assembly_s",
           "projection_s", "factor_s", "solve_s", "rest_s", "grad_norm", "converged",
           "lowest_eig", "minimum", "peak_rss_GB", "load_1min", "workers", *BASES.values()]


def _read(paths):
    """The records of JSONL files written by ``--jsonl``."""
    return [json.loads(line) for path in paths for line in open(path) if line.strip()]


def _print_table(records):
    """Print the header and the rows of :func:`table_rows`."""
    print("| " + " | ".join(COLUMNS) + " |")
    print("|" + "---|" * len(COLUMNS))
    for line in table_rows(records):
        print(line)


def table_rows(records):
    """Table rows of records: by size, in the order of RUNS, with the ratios to the base runs
    of the same size among them (records from before ``--workers`` ran one at a time)."""
    order = {r: i for i, r in enumerate(RUNS)}
    recs = sorted(records, key=lambda r: (r["nodes"], order.get(r["run"], len(order))))
    rows = []
    for nodes in sorted({r["nodes"] for r in recs}):
        mine = [r for r in recs if r["nodes"] == nodes]
        base = {r["run"]: r for r in mine if r["run"] in BASES}
        rows += [_row({"workers": 1, **r, **_ratios(r, base)}) for r in mine]
    return rows


def _ratios(r, base):
    """The ratio columns of record r, from the base runs ``base`` (run -> record) of its size."""
    return {col: _ratio(r, base.get(b)) for b, col in BASES.items()}


def _row(r):
    return "| " + " | ".join(_fmt(r.get(c, "-")) for c in COLUMNS) + " |"


def _ratio(r, b):
    """Time of run r over that of base run b; a bound when either was capped."""
    if b is None:
        return "-"
    q = r["time_s"] / b["time_s"]
    if r["capped"] and b["capped"]:
        return "?"
    return f"{'>' if r['capped'] else '<' if b['capped'] else ''}{q:.3g}"


def _fmt(v):
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


if __name__ == "__main__":  # the fresh process that run() starts for each measurement
    sys.exit(script(sys.modules[__name__]))
