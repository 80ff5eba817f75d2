"""``springfem bench stability``: stiff and extreme inputs must converge or fail loudly.

Every case builds a model and a start, then relaxes it with every
applicable run (``newton`` and ``flow`` on the ``cholmod``, ``krylov`` and ``scipy``
backends). A run's outcome is one of

- ``converged``: no NaN/Inf anywhere, gradient max-norm <= gtol, at a minimum (no
  negative Hessian eigenvalue);
- ``saddle``: converged by its gtol at a point with negative Hessian eigenvalues, in a case
  whose tolerance is loose on purpose (elsewhere that is a ``BUG``);
- ``not converged``: ``converged=False`` with the solver's message (a loud failure);
- ``ValueError``: rejected input, with the message;
- ``other minimum``: converged to a minimum (no negative eigenvalue) other than the
  first converged run's;
- ``BUG ...``: a NaN passed on, a stationary point that is not a minimum reported as
  converged, an exception other than ValueError, a missing warning, or converged runs that
  disagree.

At the end point the full Hessian's spectrum is computed (dense ``eigvalsh`` up to 3000
unknowns, else ``eigsh``): lowest and largest eigenvalue, the lowest one above the zero
cluster (rigid and floppy modes) and their ratio, the condition estimate. Eigenvalues below
minus the zero tolerance make a converged run a saddle.

Each case's verdict: ``ok`` (every run converged to a minimum and they agree), ``saddle``
(some runs of a loose case stopped at a saddle: never ``ok``), ``minima differ`` (all
converged to minima, not all the same), ``loud`` (some runs failed
loudly, the converged ones agree), ``rejected`` (ValueError as expected), ``FAIL``, or
``KNOWN`` (a failure whose cause is inside the solvers, described in the case's note).

The cases themselves (what each builds, what it expects) are in
:mod:`springfem.bench.stability_cases`; this module runs and judges them and writes the report.

Run: ``springfem bench stability [--out DIR] [--quick] [--cap S] [--only TEXT]``.
"""

from __future__ import annotations

import csv
import re
import sys
import time
import traceback
import warnings
from pathlib import Path

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import springfem
from springfem.analysis.geometry import kabsch
from springfem.bench.stability_cases import AGREE_X, CASES, MINIMA_DIFFER, Case, Setup, capture
from springfem.runs import host
from springfem.solvers.spectrum import largest_eigenvalue, lowest_modes

__all__ = ["Case", "Setup", "CASES", "AGREE_X", "RUNS", "run_case", "add_arguments", "run"]

#: Every (method, backend) pair tried.
RUNS = (("newton", "cholmod"), ("newton", "krylov"), ("newton", "scipy"),
        ("flow", "cholmod"), ("flow", "krylov"), ("flow", "scipy"))
#: Runs of ``--quick`` and of the tests: no krylov, whose AMG set-up outweighs the solves it
#: serves on sheets this small.
QUICK_RUNS = (("newton", "cholmod"), ("newton", "scipy"), ("flow", "cholmod"))
#: Hessians with at most this many rows are diagonalised densely.
DENSE_MAX = 3000
EPS = np.finfo(float).eps

COLUMNS = ("case", "group", "run", "outcome", "nit", "grad_norm", "energy", "lam_min", "lam_max",
           "lam_soft", "cond", "n_neg", "n_zero", "agree", "time_s", "note")


# --------------------------------------------------------------------------------------
# running and judging
# --------------------------------------------------------------------------------------


def spectrum(model, x):
    """Extreme eigenvalues of the Hessian at ``x``: dict of lam_min, lam_max, lam_soft, cond,
    n_neg, n_zero (zero tolerance: 1e-10 lam_max, raised to the round-off of large coordinates)."""
    H = model.hessian(x)
    if H.shape[0] <= DENSE_MAX:
        w = la.eigvalsh(H.toarray())
    else:  # pragma: no cover - the cases are small
        w = np.r_[lowest_modes(H, 24)[0], largest_eigenvalue(H)]
    lam_max = float(w[-1])
    extent = float(np.max(np.abs(x))) / max(model.lattice.a, np.finfo(float).tiny)
    zero = abs(lam_max) * max(1e-10, 1e3 * EPS * extent)
    above = w[w > zero]
    soft = float(above[0]) if len(above) else np.nan
    return {"lam_min": float(w[0]), "lam_max": lam_max, "lam_soft": soft,
            "cond": lam_max / soft if len(above) else np.inf,
            "n_neg": int(np.sum(w < -zero)), "n_zero": int(np.sum(np.abs(w) <= zero))}


def _components(lattice):
    """Connected-component label (N,) of every node, through the springs."""
    n = lattice.n_nodes
    s = lattice.springs
    graph = sp.coo_matrix((np.ones(len(s)), (s[:, 0], s[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _distance(x, y, scale, labels):
    """Max node distance of x from y after the best rigid motion of each connected piece,
    in units of ``scale``."""
    worst = 0.0
    for c in np.unique(labels):
        on = labels == c
        R, t, _ = kabsch(x[on], y[on])
        worst = max(worst, float(np.max(np.linalg.norm(x[on] @ R.T + t - y[on], axis=1))))
    return worst / scale


def run_one(setup, method, backend, cap, loose=False):
    """Relax one setup with one run; return a row dict (and the result or None)."""
    row = {"run": f"{method}/{backend}", "nit": "", "grad_norm": "", "energy": "", "agree": ""}
    t0 = time.perf_counter()

    def stop(_):
        return time.perf_counter() - t0 > cap

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            res = springfem.relax(setup.model, setup.x0, method=method, backend=backend,
                                  gtol_abs=setup.gtol, callback=stop,
                                  **setup.options.get(method, {}))
        except ValueError as err:
            res = None
            row.update(outcome="ValueError", note=str(err))
        except Exception as err:  # a traceback from deep inside: a bug
            res = None
            where = traceback.extract_tb(err.__traceback__)[-1]
            row.update(outcome="BUG: exception",
                       note=f"{type(err).__name__}: {err} ({Path(where.filename).name}:"
                            f"{where.lineno})")
    row["time_s"] = time.perf_counter() - t0
    row["warnings"] = [f"{w.category.__name__}: {w.message}" for w in caught]
    if res is None:
        return row, None
    row.update(nit=int(res.nit), grad_norm=float(res.grad_norm), energy=float(res.energy))
    finite = (np.all(np.isfinite(res.x)) and np.isfinite(res.energy)
              and np.isfinite(res.grad_norm))
    if not finite:
        row.update(outcome="BUG: NaN/Inf in the result", note=res.message)
        return row, None
    row.update(spectrum(setup.model, res.x))
    if res.converged and not row["n_neg"]:
        row.update(outcome="converged", note="")
    elif res.converged:
        row.update(outcome="saddle" if loose else "BUG: saddle reported converged",
                   note=f"{row['n_neg']} negative Hessian eigenvalue"
                        + ("s" if row["n_neg"] != 1 else "") + (" (loose gtol)" if loose else ""))
    else:
        capped = " (wall-time cap)" if res.status == 3 else ""
        row.update(outcome="not converged", note=f"{res.message}{capped}")
    return row, res


def _judge_agreement(setup, rows, results, loose):
    """Fill each compared row's ``agree`` (aligned distance / a to its reference: the first
    converged run of its method, or the invariance reference) and flag disagreements.

    A run that stopped at a saddle (loose cases) is measured, never taken as the reference:
    its distance is to the first run of its method that reached a minimum.
    """
    compared = ("converged", "not converged") if setup.compare_all else ("converged",)
    measured = [(row, res) for row, res in zip(rows, results)
                if res is not None and row["outcome"] in compared + ("saddle",)
                and "wall-time cap" not in row["note"]]  # a capped run stopped mid-way
    first = {}
    for row, res in measured:
        if row["outcome"] != "saddle":
            first.setdefault(row["run"].split("/")[0], (row["run"], res.x))
    labels = _components(setup.model.lattice) if measured else None
    for row, res in measured:
        reference = first.get(row["run"].split("/")[0])
        if setup.reference is not None:
            d = _distance(setup.transform(res.x), setup.reference(row["run"]), 1.0, labels)
        elif reference is None:
            continue  # only saddles: nothing to measure against
        elif reference[0] == row["run"]:
            d = 0.0
        else:
            d = _distance(res.x, reference[1], setup.scale, labels)
        row["agree"] = d
        what = "the invariance reference" if setup.reference is not None else \
            "the first converged run"
        if d > setup.agree_tol and not loose and row["outcome"] == "converged" \
                and row["n_neg"] == 0:
            # Started near a saddle, runs that take other steps may end in other minima.
            row.update(outcome="other minimum",
                       note=f"{d:.2e} a from {what}, also a minimum (no negative eigenvalue)")
        elif d > setup.agree_tol and not loose:
            row.update(outcome="BUG: disagrees",
                       note=f"{d:.2e} a from {what} (tolerance {setup.agree_tol:.1e})")


def run_case(case, quick=True, runs=None, cap=60.0):
    """Run one case; return ``(verdict, rows)``.

    Parameters
    ----------
    case : Case
    quick : bool
        Small sheets (5 x 5) rather than 7 x 7.
    runs : sequence of (method, backend), optional
        Default :data:`QUICK_RUNS` when quick, else :data:`RUNS` (cholmod runs are skipped
        without CHOLMOD).
    cap : float
        Wall-time cap per run (s): a capped run is "not converged".

    Returns
    -------
    verdict : str
        ``ok``, ``loud``, ``rejected``, ``FAIL: ...`` or ``KNOWN: ...``.
    rows : list of dict
        One per run, keys :data:`COLUMNS` (without case and group) plus ``warnings``.
    """
    runs = (QUICK_RUNS if quick else RUNS) if runs is None else runs
    if not springfem.solvers.linalg.have_cholmod():
        runs = [r for r in runs if r[1] != "cholmod"]
    setup = capture(lambda: case.build(quick))
    rows, results = [], []
    for method, backend in runs:
        if setup.error is not None:
            row, res = {"run": f"{method}/{backend}", "outcome": "ValueError",
                        "note": f"at build: {setup.error}", "warnings": [], "time_s": 0.0}, None
        else:
            row, res = run_one(setup, method, backend, cap, case.loose)
        row["warnings"] = setup.build_warnings + row["warnings"]
        rows.append(row)
        results.append(res)
    _judge_agreement(setup, rows, results, case.loose)
    return _verdict(case, rows), rows


def _verdict(case, rows):
    problems, known, saddles = [], [], []
    if case.expect == "reject":
        for row in rows:
            if row["outcome"] != "ValueError" or not re.search(case.match, row["note"]):
                problems.append(f"{row['run']}: expected a ValueError matching "
                                f"{case.match!r}, got {row['outcome']} {row['note']!r}")
    else:
        for row in rows:
            if row["outcome"].startswith("BUG") or row["outcome"] == "ValueError":
                problems.append(f"{row['run']}: {row['outcome']} ({row['note']})")
            if row["outcome"] == "other minimum":
                known.append(f"{row['run']} ends in another minimum, {row['agree']:.2g} a away")
            if row["outcome"] == "saddle":
                away = "" if row["agree"] == "" else f", {row['agree']:.2g} a from a minimum"
                plural = "s" if row["n_neg"] != 1 else ""
                saddles.append(f"{row['run']} ends at a saddle ({row['n_neg']} negative "
                               f"eigenvalue{plural}{away})")
            if case.match and not any(re.search(case.match, w) for w in row["warnings"]):
                problems.append(f"{row['run']}: no warning matching {case.match!r}")
    if problems:
        return ("KNOWN: " if case.known else "FAIL: ") + "; ".join(problems[:3])
    if saddles:
        return "saddle: " + "; ".join(saddles + known)
    if known:
        return "minima differ: " + "; ".join(known[:3]) + ("; ..." if len(known) > 3 else "")
    if case.expect == "reject":
        return "rejected"
    at_minima = all(r["outcome"] == "converged" and not r.get("n_neg") for r in rows)
    return "ok" if at_minima else "loud"


# --------------------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------------------


def add_arguments(parser):
    """Options of ``springfem bench stability``."""
    parser.add_argument("--out", metavar="DIR", default="benchmarks",
                        help="folder for STABILITY.md and stability.csv (default: benchmarks)")
    parser.add_argument("--quick", action="store_true",
                        help="the cases marked quick only, 5 x 5 sheets, runs " +
                             ", ".join("/".join(r) for r in QUICK_RUNS))
    parser.add_argument("--cap", type=float, default=60.0, metavar="S",
                        help="wall-time cap per run in seconds (default 60)")
    parser.add_argument("--only", metavar="TEXT", default=None,
                        help="run only the cases whose name contains TEXT")


def _fmt(v):
    if isinstance(v, float):
        return "inf" if v == np.inf else f"{v:.3g}"
    return str(v)


def _markdown(argv, verdicts, table, quick, elapsed):
    lines = [
        "# Stability suite", "",
        "Generated by", "", f"    springfem bench stability {' '.join(argv)}".rstrip(), "",
        f"on {time.strftime('%Y-%m-%d')}, {'5 x 5' if quick else '7 x 7'} sheets unless the case "
        f"says otherwise, in {elapsed:.0f} s on {host.describe()}. Every case starts from the "
        "same positions for "
        "every run; `agree` is the max node distance after rigid alignment, in units of a, "
        "to the first converged run of the same method (invariance cases: to the reference "
        "sheet, scaled or translated back). Eigenvalues are those of the full Hessian at the "
        "end point (units of k); `lam_soft` is the lowest above the zero cluster (rigid and "
        "floppy modes, `n_zero` of them), `cond` = lam_max / lam_soft, `n_neg` the number "
        "below the zero tolerance.", "",
        "Verdicts: ok (all converged to minima and agree), saddle (a run of a case with a "
        "loose tolerance on purpose stopped at a saddle: negative eigenvalues; never ok), "
        "minima differ (all converged to minima, not all the same one: see below), loud "
        "(some runs stopped with converged=False and "
        "a message, no NaN, converged ones agree), rejected (ValueError as expected), FAIL, "
        "KNOWN (a failure inside the solvers, see the notes).", "",
        "## Cases", "", "| case | group | verdict |", "|---|---|---|"]
    for case, verdict in verdicts:
        lines.append(f"| {case.name} | {case.group} | {verdict.replace('|', '/')} |")
    lines += ["", "## Runs", "", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for row in table:
        lines.append("| " + " | ".join(_fmt(row.get(c, "")).replace("|", "/") for c in COLUMNS)
                     + " |")
    known = {c.known for c, v in verdicts if v.startswith("KNOWN") and c.known}
    if any(v.startswith("minima differ") for _, v in verdicts):
        lines += ["", "## Minima differ", "", MINIMA_DIFFER]
    if known:
        lines += ["", "## Known failures", ""] + [f"- {k}" for k in sorted(known)]
    return "\n".join(lines) + "\n"


def run(args):
    """Run the suite; write STABILITY.md and stability.csv; 0 if no case FAILs, else 1."""
    argv = ([f"--out {args.out}"] + (["--quick"] if args.quick else [])
            + ([f"--cap {args.cap:g}"] if args.cap != 60.0 else [])
            + ([f"--only {args.only!r}"] if args.only else []))
    cases = [c for c in CASES if (c.quick or not args.quick)
             and (args.only is None or args.only in c.name)]
    if not cases:
        print(f"springfem: error: no case matches {args.only!r}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    verdicts, table = [], []
    for case in cases:
        verdict, rows = run_case(case, quick=args.quick, cap=args.cap)
        verdicts.append((case, verdict))
        for row in rows:
            note = "; ".join([row.get("note", "")] + row.get("warnings", []))
            table.append({**row, "case": case.name, "group": case.group,
                          "note": note.strip("; ")})
        print(f"{case.name:<52} {verdict}", flush=True)
    elapsed = time.perf_counter() - t0
    (out / "STABILITY.md").write_text(_markdown(argv, verdicts, table, args.quick, elapsed))
    with open(out / "stability.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(table)
    print(f"wrote {out / 'STABILITY.md'} and {out / 'stability.csv'}")
    return 1 if any(v.startswith("FAIL") for _, v in verdicts) else 0
