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

Besides FIDELITY.md and fidelity.csv a run draws ``fidelity.png``, the flow's cost against
its fidelity: per ensemble and scheme, the fraction of realisations that end in the
reference's minimum and the mean factorisations per run, against ``tol``. ``--plot CSV``
draws that diagram from an existing fidelity.csv without running anything.

Run: ``springfem bench fidelity [--out DIR] [--quick] [--jobs J] [--only TEXT]
[--schemes S,...] [--tols T,...] [--refs DIR] [--plot CSV]``.
"""

from __future__ import annotations

import csv
import sys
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
from springfem.solvers.flow import SCHEMES
from springfem.solvers.relaxation import relax
from springfem.solvers.starts import flat_start

__all__ = ["ENSEMBLES", "TOLERANCES", "reference", "flow_run", "realisation", "setup",
           "read_rows", "cost_curves", "plot_cost", "add_arguments", "run"]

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
TOLERANCES = {"rodas4": (1e-2, 1e-3, 1e-4), "rodas3": (1e-2, 1e-3, 1e-4),
              "euler": (1e-3, 1e-4, 1e-5, 1e-6)}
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
    parser.add_argument("--plot", metavar="CSV", default=None,
                        help="only draw the cost-fidelity diagram (fidelity.png in --out) "
                             "from an existing fidelity.csv; runs nothing")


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


def read_rows(path):
    """The rows of a ``fidelity.csv`` (:data:`COLUMNS`) as dicts of numbers and booleans."""
    ints = ("seed", "nfactor", "nflow", "nreject", "nit", "ref_nlu")
    rows = []
    with open(path, newline="") as fh:
        for r in csv.DictReader(fh):
            missing = [c for c in ("ensemble", "tol", "same", "nfactor") if r.get(c) is None]
            if missing:
                raise ValueError(f"{path}: not a fidelity.csv (no column {missing[0]!r})")
            row = {k: (v == "True" if k in ("same", "ref_minimum") else
                       int(v) if k in ints else v if k in ("ensemble", "scheme") else float(v))
                   for k, v in r.items() if v not in (None, "")}
            rows.append(row)
    return rows


def cost_curves(summary):
    """The flow's fidelity and cost against its tolerance, per ensemble and scheme.

    Parameters
    ----------
    summary : list of dict
        Rows of :func:`_summary` (per ensemble, scheme and tol: ``count``, ``same``,
        ``nfactor``, ``time_s``).

    Returns
    -------
    dict
        ``(ensemble, scheme)`` -> dict of arrays over the tolerances tried, loose to tight:
        ``tol`` (units of a), ``same`` (fraction of realisations ending in the reference's
        minimum), ``count``, ``nfactor`` (mean factorisations per run), ``time_s`` (mean CPU
        seconds per run).
    """
    out = {}
    for s in summary:
        c = out.setdefault((s["ensemble"], s.get("scheme", DEFAULT_SCHEME)),
                           {k: [] for k in ("tol", "same", "count", "nfactor", "time_s")})
        c["tol"].append(s["tol"])
        c["same"].append(s["same"] / s["count"])
        c["count"].append(s["count"])
        c["nfactor"].append(s["nfactor"])
        c["time_s"].append(s["time_s"])
    for c in out.values():
        order = np.argsort(c["tol"])[::-1]
        for k in c:
            c[k] = np.asarray(c[k])[order]
    return out


def plot_cost(summary, path):
    """Draw :func:`cost_curves` to the PNG ``path``: fraction in the reference's minimum
    (top) and factorisations per run (bottom) against ``tol``, tighter to the right; one
    colour and marker per ensemble, one line style per scheme, the schemes' default ``tol``
    dotted. Returns ``path`` as a string."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = cost_curves(summary)
    # one colour and marker per ensemble, the markers shrinking so that coinciding points
    # (several ensembles at 30/30) stay visible as nested shapes; line style per scheme
    looks = {name: (f"C{i}", "osD^v"[i % 5], 10 - 1.5 * i) for i, name in enumerate(ENSEMBLES)}
    lines = {"rodas4": "-", "rodas3": "-.", "euler": "--"}
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8.4, 6.4))
    for (name, scheme), c in curves.items():
        colour, marker, size = looks.get(name, ("k", "x", 6))
        kw = {"color": colour, "ls": lines.get(scheme, ":"), "marker": marker, "ms": size,
              "mfc": colour if scheme == DEFAULT_SCHEME else "none", "mew": 1.2}
        floppy = " (no isolated minimum)" if name in FLOPPY else ""
        top.semilogx(c["tol"], c["same"], label=f"{name}{floppy}, {scheme}", **kw)
        bottom.loglog(c["tol"], c["nfactor"], **kw)
    for scheme, tol in SCHEMES.items():
        if any(s == scheme for _, s in curves):
            for ax in (top, bottom):
                ax.axvline(tol, color="grey", lw=0.8, ls=":")
            top.annotate(f"{scheme} default", (tol, 0.5), rotation=90, fontsize=7,
                         color="grey", xytext=(3, 0), textcoords="offset points")
    n = sorted({int(k) for c in curves.values() for k in c["count"]})
    top.set_ylabel("fraction in the reference minimum")
    top.set_ylim(-0.03, 1.03)
    top.set_title("flow: fidelity and cost against tol (" + "/".join(map(str, n))
                  + " realisations each)", fontsize=10)
    bottom.set_ylabel("factorisations per run")
    bottom.set_xlabel("step-error tolerance tol (a), tighter to the right")
    bottom.invert_xaxis()  # shared: inverts both
    for ax in (top, bottom):
        ax.grid(True, which="major", lw=0.3)
    fig.legend(*top.get_legend_handles_labels(), loc="center right", fontsize=7,
               title=f"ensemble, scheme ({DEFAULT_SCHEME}: filled)", title_fontsize=7)
    fig.tight_layout(rect=(0, 0, 0.72, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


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


def _plot_only(args):
    """``--plot CSV``: fidelity.png in ``--out`` from an existing fidelity.csv."""
    try:
        rows = read_rows(args.plot)
    except (OSError, ValueError) as err:
        print(f"springfem: error: --plot: {err}", file=sys.stderr)
        return 2
    if not rows:
        print(f"springfem: error: --plot: {args.plot} has no rows", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"wrote {plot_cost(_summary(rows), out / 'fidelity.png')}")
    return 0


def run(args):
    """Run the benchmark; write FIDELITY.md and fidelity.csv (rows as they come) and
    fidelity.png; with ``--plot CSV`` only the diagram, from that file."""
    if args.plot is not None:
        return _plot_only(args)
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
    plot_cost(summary, out / "fidelity.png")
    print("; ".join(f"default tol of {x}: {t}" for x, t in tols.items())
          + f"; wrote {out / 'FIDELITY.md'}, {out / 'fidelity.csv'} and {out / 'fidelity.png'}")
    return 0
