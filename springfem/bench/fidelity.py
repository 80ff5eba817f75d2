"""``springfem bench fidelity``: does the gradient flow end where the true flow ends?

The physical relaxation is the end of the overdamped gradient flow dx/dt = -grad E. Each
realisation is integrated twice from the same start:

- the *reference*: ``scipy.integrate.solve_ivp`` with BDF at ``rtol = 1e-8``
  (``atol = 1e-10`` a), the sparse Hessian as (minus) the Jacobian, until the gradient
  max-norm drops below ``1e-10`` k a; then trust-region Newton polishes it to
  ``gtol = 1e-12`` and the full Hessian's spectrum says whether the end is a minimum
  (no eigenvalue below ``-1e-8`` times the largest);
- the project's flow (``method = "flow"``) at each step-error tolerance ``tol``, to its
  default ``gtol``, its end polished by Newton to ``gtol = 1e-12`` like the reference (so that
  the stopping test's slack along soft modes, up to gtol / lambda_soft, is not counted).

A run *ends in the reference's minimum* when the rmsd of the two end points after the best
rigid alignment (:func:`springfem.analysis.geometry.kabsch`) is below ``1e-6`` a. Per ensemble and
tolerance the table gives that fraction, the largest rmsd, and the cost (factorisations,
flow steps, rejected steps, Newton iterations, CPU seconds). Tolerances are tried from loose
to tight; with the schemes of :data:`STOP_EARLY` an ensemble stops at the first tolerance at
which every realisation ends in the reference's minimum (the tighter ones cost more and the
default is the cheapest that passes everywhere).

Ensembles (30 realisations each, seeds 0..29; ``--quick``: 4):

- ``random flat``, ``random flat paper``: random 8 x 8 sheets (lattice seed = start seed),
  flat plus 1e-3 a of seeded out-of-plane noise, without bending and with paper bending
  (no edge springs: the shaping protocol's first relaxation);
- ``random shaped``, ``random shaped paper``: the same sheets relaxed flat by Newton, edge
  springs of ratio 0.1 added in that state, placed on the 3 pi / 2 cylinder as the shaping
  protocol does (:func:`springfem.protocols.shape.wrapped_start`);
- ``puckered flat paper``: the puckered 7 x 7 sheet, flat plus seeded noise, paper bending.

Schemes (``--schemes``): the flow's ``rodas4`` (default) and ``euler`` side by side, each on
its own ladder of tolerances (:data:`TOLERANCES`). ``--refs DIR`` keeps the reference
integrations (the bulk of the run's time) in DIR and reuses them.

Run: ``springfem bench fidelity [--out DIR] [--quick] [--jobs J] [--only TEXT]
[--schemes S,...] [--tols T,...] [--refs DIR]``.
"""

from __future__ import annotations

import csv
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import scipy.integrate as si
import scipy.linalg as la

from springfem import lattices
from springfem.analysis.geometry import kabsch
from springfem.energy.model import Model
from springfem.protocols.shape import wrapped_start
from springfem.runs import ensemble, host
from springfem.solvers.relaxation import relax
from springfem.solvers.starts import flat_start

__all__ = ["ENSEMBLES", "TOLERANCES", "reference", "flow_run", "realisation", "setup",
           "add_arguments", "run"]

#: Ensemble name -> (lattice, bending, start): lattice "random" (8 x 8) or "puckered"
#: (7 x 7), bending None or "paper", start "flat" or "shaped".
ENSEMBLES = {
    "random flat": ("random", None, "flat"),
    "random flat paper": ("random", "paper", "flat"),
    "random shaped": ("random", None, "shaped"),
    "random shaped paper": ("random", "paper", "shaped"),
    "puckered flat paper": ("puckered", "paper", "flat"),
}
#: Ensembles without isolated minima (a continuum of zero-energy states): their end point
#: drifts along the valley with the integration error, so they do not choose a default.
FLOPPY = ("random flat",)
#: Step-error tolerances of the flow per scheme, loose to tight (units of a).
TOLERANCES = {"rodas4": (1e-2, 1e-3, 1e-4), "euler": (1e-3, 1e-4, 1e-5, 1e-6)}
#: Schemes whose ladder stops at the first tolerance at which every realisation of an
#: ensemble ends in the reference's minimum (the tighter ones cost several times more);
#: the others run every tolerance of theirs, so the default is measured, not inferred.
STOP_EARLY = ("euler",)
#: The scheme benchmarked when none is named.
DEFAULT_SCHEME = "rodas4"
#: Same minimum: aligned rmsd below this (units of a).
SAME = 1e-6
#: Gradient max-norm at which the reference integration stops, and of the final polish.
REF_GTOL, POLISH_GTOL = 1e-10, 1e-12
#: Shaping: angle of the goal cylinder and edge-spring ratio (the shaping protocol's).
ANGLE, EDGE = 1.5 * np.pi, 0.1

COLUMNS = ("ensemble", "scheme", "seed", "tol", "rmsd", "same", "nfactor", "nflow", "nreject",
           "nit", "time_s", "ref_minimum", "ref_time_s", "ref_nlu")


def setup(name, seed):
    """Model and start of realisation ``seed`` of ensemble ``name``.

    Returns
    -------
    model : springfem.Model
    x0 : ndarray, shape (N, 3)
    """
    kind, bending, start = ENSEMBLES[name]
    lat = lattices.random(8, 8, seed=seed) if kind == "random" else lattices.puckered(7, 7)
    model = Model(lat, bending=bending)
    x0 = flat_start(lat, 1e-3, seed)
    if start == "shaped":
        x_flat = relax(model, x0, method="newton").x
        lat = lattices.with_edge_springs(lat, ratio=EDGE, reference=x_flat)
        model = Model(lat, bending=bending)
        x0, _ = wrapped_start(lat, x_flat, ANGLE)
    return model, x0


def _polish(model, x):
    return relax(model, x, method="newton", gtol=POLISH_GTOL, maxiter=200).x


def reference(model, x0, rtol=1e-8, atol=1e-10, t_max=1e12):
    """Tight integration of dx/dt = -grad E from ``x0`` (scipy BDF), polished by Newton.

    Returns
    -------
    dict
        ``x`` (N, 3) the end point, ``minimum`` (no eigenvalue of the Hessian below -1e-8
        times the largest), ``t`` (flow time reached), ``nlu`` (BDF factorisations),
        ``time_s``.
    """
    t0 = time.perf_counter()

    def rhs(t, x):
        return -model.evaluate(x, 1)[1]

    def jac(t, x):
        return -model.evaluate(x, 2)[2]

    def stop(t, x):
        return np.max(np.abs(model.evaluate(x, 1)[1])) - REF_GTOL

    stop.terminal = True
    sol = si.solve_ivp(rhs, (0.0, t_max), np.ravel(x0), method="BDF", rtol=rtol, atol=atol,
                       jac=jac, events=stop)
    x = _polish(model, sol.y[:, -1].reshape(-1, 3))
    lam = la.eigvalsh(model.hessian(x).toarray())
    return {"x": x, "minimum": bool(lam[0] >= -1e-8 * lam[-1]), "t": float(sol.t[-1]),
            "nlu": int(sol.nlu), "time_s": time.perf_counter() - t0}


def flow_run(model, x0, tol, x_ref, scheme=DEFAULT_SCHEME):
    """The project's flow (``scheme``) at ``tol`` (None: the scheme's default); its end
    polished and compared with ``x_ref``. Time is CPU time of this process."""
    t0 = time.process_time()
    opts = {} if tol is None else {"tol": tol}  # None: the scheme's default
    res = relax(model, x0, method="flow", scheme=scheme, maxiter=100_000, **opts)
    seconds = time.process_time() - t0
    rmsd = kabsch(_polish(model, res.x), x_ref)[2]
    return {"scheme": scheme, "tol": tol, "rmsd": rmsd, "same": bool(rmsd < SAME),
            "nfactor": int(res.nfactor), "nflow": int(res.get("nflow", 0) or 0),
            "nreject": int(res.get("nreject", 0) or 0), "nit": int(res.nit),
            "time_s": seconds, "converged": bool(res.converged)}


def cached_reference(model, x0, path=None):
    """:func:`reference`, read from the ``.npz`` file ``path`` if it exists, else computed
    and (with a path) written there."""
    if path is not None and Path(path).exists():
        with np.load(path) as z:
            return {"x": z["x"], "minimum": bool(z["minimum"]), "t": float(z["t"]),
                    "nlu": int(z["nlu"]), "time_s": float(z["time_s"])}
    ref = reference(model, x0)
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(path).with_suffix(".tmp.npz")
        np.savez(tmp, **ref)
        tmp.replace(path)
    return ref


def realisation(params):
    """One realisation at the tolerances ``params["tols"]`` (an ensemble task).

    ``params``: ``ensemble``, ``seed``, ``tols``, optionally ``scheme`` (default
    :data:`DEFAULT_SCHEME`), ``ref`` (a reference computed before: it is then not recomputed)
    and ``cache`` (a folder of references, :func:`cached_reference`). Returns ``ref`` (the
    reference's dict with ``x``) and ``runs`` (one dict per tolerance).
    """
    model, x0 = setup(params["ensemble"], params["seed"])
    ref = params.get("ref")
    if ref is None:
        cache = params.get("cache")
        path = None if cache is None else (
            Path(cache) / f"{params['ensemble'].replace(' ', '-')}-{params['seed']}.npz")
        ref = cached_reference(model, x0, path)
    scheme = params.get("scheme", DEFAULT_SCHEME)
    return {"ref": ref, "runs": [flow_run(model, x0, tol, ref["x"], scheme)
                                 for tol in params["tols"]]}


def add_arguments(parser):
    """Options of ``springfem bench fidelity``."""
    parser.add_argument("--out", metavar="DIR", default="benchmarks",
                        help="folder for FIDELITY.md and fidelity.csv (default: benchmarks)")
    parser.add_argument("--quick", action="store_true",
                        help="4 realisations per ensemble instead of 30")
    parser.add_argument("--jobs", type=int, default=1, metavar="J",
                        help="worker processes (default 1)")
    parser.add_argument("--only", metavar="TEXT", default=None,
                        help="run only the ensemble named TEXT, or those whose name contains "
                             "it")
    parser.add_argument("--schemes", metavar="S,S,...", default=",".join(TOLERANCES),
                        help="flow schemes to benchmark side by side (default "
                             + ",".join(TOLERANCES) + ")")
    parser.add_argument("--tols", metavar="T,T,...", default=None,
                        help="step-error tolerances, loose to tight, for every scheme "
                             "(default per scheme: "
                             + "; ".join(f"{k} " + ",".join(f"{t:g}" for t in v)
                                         for k, v in TOLERANCES.items()) + ")")
    parser.add_argument("--refs", metavar="DIR", default=None,
                        help="keep the reference integrations in DIR (one .npz per "
                             "realisation) and reuse those found there")


def _summary(rows):
    """Per (ensemble, scheme, tol): count, fraction same, largest rmsd, mean cost."""
    out = []
    keys = dict.fromkeys((r["ensemble"], r.get("scheme", DEFAULT_SCHEME)) for r in rows)
    for name, scheme in keys:
        mine = [r for r in rows if r["ensemble"] == name
                and r.get("scheme", DEFAULT_SCHEME) == scheme]
        for tol in sorted({r["tol"] for r in mine}, reverse=True):
            g = [r for r in mine if r["tol"] == tol]
            out.append({"ensemble": name, "scheme": scheme, "tol": tol, "count": len(g),
                        "same": sum(r["same"] for r in g), "max_rmsd": max(r["rmsd"] for r in g),
                        **{k: float(np.mean([r.get(k, 0) for r in g]))
                           for k in ("nfactor", "nflow", "nreject", "nit", "time_s")}})
    return out


def chosen_tol(summary, scheme=None):
    """The loosest tolerance at which every realisation of every ensemble with isolated
    minima (not in :data:`FLOPPY`) ends in the reference's minimum, or None: per ensemble
    the first (loosest) tolerance that passes, then the tightest of those. With
    ``scheme``, only that scheme's rows count."""
    summary = [s for s in summary if s["ensemble"] not in FLOPPY]
    if scheme is not None:
        summary = [s for s in summary if s.get("scheme", DEFAULT_SCHEME) == scheme]
    first = {}
    for s in summary:  # tolerances run loose to tight: keep each ensemble's loosest pass
        if s["same"] == s["count"]:
            first[s["ensemble"]] = max(first.get(s["ensemble"], 0.0), s["tol"])
    names = {s["ensemble"] for s in summary}
    return min(first.values()) if names and set(first) == names else None


def _markdown(argv, summary, refs, elapsed, where, tols):
    lines = ["# Gradient-flow fidelity", "", "Generated by", "",
             f"    springfem bench fidelity {' '.join(argv)}".rstrip(), "",
             f"on {time.strftime('%Y-%m-%d')} in {elapsed:.0f} s on {where} (times are "
             "indicative only).", "",
             "Each realisation is integrated by scipy's BDF (rtol 1e-8, the sparse Hessian as "
             "Jacobian) until the gradient max-norm is below 1e-10 k a, polished by Newton to "
             "1e-12 k a, and by `method = \"flow\"` with each `scheme` at each `tol`, its end "
             f"polished the same way. Same minimum: rmsd after rigid alignment below {SAME:g} "
             "a. Tolerances go from loose to tight; with `euler` an ensemble stops at the first at "
             "which all of its realisations end in the reference's minimum. Costs are means per "
             "run "
             "(flow only, polish excluded; seconds of CPU).", "",
             "| ensemble | scheme | tol | n | in reference minimum | largest rmsd (a) "
             "| factorisations | flow steps | rejected | iterations | seconds |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summary:
        lines.append(f"| {s['ensemble']} | {s['scheme']} | {s['tol']:g} | {s['count']} | "
                     f"{s['same']}/{s['count']} | {s['max_rmsd']:.2g} | {s['nfactor']:.0f} | "
                     f"{s['nflow']:.0f} | {s['nreject']:.0f} | {s['nit']:.0f} | "
                     f"{s['time_s']:.2f} |")
    lines += ["", "Reference integrations:", "",
              "| ensemble | n | minima | mean BDF factorisations | mean seconds |",
              "|---|---|---|---|---|"]
    for name, rs in refs.items():
        lines.append(f"| {name} | {len(rs)} | {sum(r['minimum'] for r in rs)}/{len(rs)} | "
                     f"{np.mean([r['nlu'] for r in rs]):.0f} | "
                     f"{np.mean([r['time_s'] for r in rs]):.1f} |")
    lines += [""]
    for scheme, tol in tols.items():
        lines.append(f"Cheapest tolerance of `{scheme}` at which every realisation of every "
                     "ensemble with isolated minima (all but "
                     f"{', '.join(repr(f) for f in FLOPPY)}) ends in the reference's minimum: "
                     f"{'none of those tried' if tol is None else f'{tol:g}'}.")
    return "\n".join(lines) + "\n"


def run(args):
    """Run the benchmark; write FIDELITY.md and fidelity.csv (rows as they come)."""
    argv = ([f"--out {args.out}"] + (["--quick"] if args.quick else [])
            + ([f"--jobs {args.jobs}"] if args.jobs != 1 else [])
            + ([f"--only {args.only!r}"] if args.only else [])
            + ([f"--schemes {args.schemes}"] if args.schemes != ",".join(TOLERANCES) else [])
            + ([f"--tols {args.tols}"] if args.tols else [])
            + (["--refs DIR"] if args.refs else []))
    schemes = [x.strip() for x in args.schemes.split(",") if x.strip()]
    unknown = [x for x in schemes if x not in TOLERANCES]
    if unknown:
        raise SystemExit(f"--schemes: unknown {unknown}; known: {', '.join(TOLERANCES)}")
    ladders = {x: TOLERANCES[x] if not args.tols else
               tuple(float(t) for t in args.tols.split(",")) for x in schemes}
    names = ([args.only] if args.only in ENSEMBLES else
             [n for n in ENSEMBLES if args.only is None or args.only in n])
    seeds = range(4 if args.quick else 30)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    load = host.describe()  # at the start
    executor = ProcessPoolExecutor(args.jobs) if args.jobs > 1 else None
    rows, refs = [], {}
    with open(out / "fidelity.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for name in names:
            cached = {}
            for scheme in schemes:
                for tol in ladders[scheme]:
                    params = [{"ensemble": name, "seed": s, "tols": [tol], "scheme": scheme,
                               "ref": cached.get(s), "cache": args.refs} for s in seeds]
                    done = ensemble.run(realisation, params, executor=executor, merge=False)
                    for s, d in zip(seeds, done):
                        cached[s] = d["ref"]
                        row = {"ensemble": name, "seed": s, **d["runs"][0],
                               "ref_minimum": d["ref"]["minimum"],
                               "ref_time_s": d["ref"]["time_s"], "ref_nlu": d["ref"]["nlu"]}
                        rows.append(row)
                        writer.writerow(row)
                    fh.flush()
                    g = [r for r in rows if r["ensemble"] == name and r["scheme"] == scheme
                         and r["tol"] == tol]
                    print(f"{name:<22} {scheme:<7} tol {tol:<6g} "
                          f"{sum(r['same'] for r in g)}/{len(g)} same, "
                          f"max rmsd {max(r['rmsd'] for r in g):.2g}, "
                          f"{np.mean([r['nfactor'] for r in g]):.0f} factorisations, "
                          f"{time.perf_counter() - t0:.0f} s", flush=True)
                    if scheme in STOP_EARLY and all(r["same"] for r in g):
                        break
            refs[name] = list(cached.values())
    if executor is not None:
        executor.shutdown()
    summary = _summary(rows)
    tols = {x: chosen_tol(summary, x) for x in schemes}
    (out / "FIDELITY.md").write_text(_markdown(argv, summary, refs, time.perf_counter() - t0,
                                               load, tols))
    print("; ".join(f"default tol of {x}: {t}" for x, t in tols.items())
          + f"; wrote {out / 'FIDELITY.md'} and {out / 'fidelity.csv'}")
    return 0
