"""Work-precision diagrams: error against wall time for every solver on the same start.

``springfem bench precision [SCENE ...] --out DIR [--budget S] [--quick]``

For each scene, every applicable solver/backend (newton -- lagged-preconditioner Newton-CG
-- and flow with cholmod, krylov and scipy (small sheets only); newton-exact, Newton with
the exact subproblem; flow-direct, the flow with a factorisation per step; plbfgs; lbfgs;
fire) relaxes the same start. Along the run a callback records the wall time and a copy of
the positions (all iterations at first, then on a geometric grid of iterations so that
memory stays bounded: which iterations are sampled does not depend on the machine's speed
or load); the errors are computed after the run, and the time spent inside the callback is
subtracted from the clock, so measuring does not inflate the timed cost. Per sample:

- ``energy_error``: E - E*,
- ``position_error``: ||x - x*|| / sqrt(N) after the best rigid alignment (Kabsch),
- ``grad_norm``: gradient max-norm over the free coordinates (units of k a).

The reference x* is newton-exact/cholmod (Newton with the exact subproblem) driven to the
round-off floor (it stops when the gradient has not improved for a few iterations). Its own
uncertainty, the *reference floor*, is measured by perturbing x* by 1e-8 a and polishing
again: position errors below that floor carry no information. A run whose end point is
further than ``--same-tol`` (1e-3 a) from x* landed in a different minimum: it is flagged,
and measured against that minimum, located by polishing its end point with
newton-exact/cholmod to the floor (minima B, C, ... ; runs that end in the same one share it).
Ratios to the fastest are taken among the runs of one minimum.

Outputs in DIR: ``precision.csv`` (one row per sample), ``precision.json`` (per run summary),
``precision.md`` (the time each run needs to reach position error 1e-4, 1e-8 and 1e-12, and
its ratio to the fastest) and per scene ``<scene>-position.png``, ``<scene>-energy.png``,
``<scene>-gradient.png`` (log-log, one line per run, each run with its own colour and marker,
the same in every figure: :data:`STYLES`).
"""

from __future__ import annotations

import csv
import importlib.resources
import json
import math
import os
import sys
import tomllib
from pathlib import Path

import numpy as np

import springfem
from springfem.bench.recorder import Recorder, aligned_rms, measure, rms, time_to
from springfem.energy.problem import Problem
from springfem.protocols.shape import goal_start
from springfem.runs import host
from springfem.runs.progress import Progress
from springfem.scene import (
    SceneError,
    bending_options,
    build,
    build_lattice,
    load_scene,
    relax_options,
)
from springfem.solvers import relax
from springfem.solvers.flow import SCHEMES
from springfem.solvers.linalg import have_cholmod
from springfem.solvers.starts import relaxed_flat

__all__ = ["add_arguments", "run", "DEFAULT_SCENES", "SCENES", "packaged_scene", "RUNS",
           "TARGETS", "STYLES", "style", "Recorder", "reference_minimum", "measure", "time_to",
           "prepare"]

def _direct():
    """The reference's factorisation: CHOLMOD, or scipy's where CHOLMOD is missing."""
    return "cholmod" if have_cholmod() else "scipy"


def reference_run():
    """The run that computes x*: Newton with the exact subproblem (a direct solve per step)
    on ``cholmod``, or on ``scipy`` without CHOLMOD."""
    return f"newton-exact/{_direct()}"


#: ``method/backend``; ``newton-exact`` is Newton with ``subproblem="exact"``,
#: ``flow-direct`` the flow with ``steps="direct"``, ``flow-SCHEME`` (``flow-euler``,
#: ``flow-rodas3``) with that ``scheme`` (:data:`springfem.solvers.flow.SCHEMES`).
RUNS = ("newton/cholmod", "newton-exact/cholmod", "newton/krylov", "newton-exact/krylov",
        "newton/scipy", "plbfgs/cholmod", "flow/cholmod", "flow-direct/cholmod", "flow/krylov",
        "flow/scipy", "lbfgs", "fire")


def run_options(run):
    """``(method, relax keyword arguments)`` of a run name such as ``newton-exact/cholmod``."""
    method, _, backend = run.partition("/")
    kw = {"backend": backend} if backend else {}
    if method.endswith("-exact"):
        method, kw["subproblem"] = method[:-len("-exact")], "exact"
    elif method.endswith("-direct"):
        method, kw["steps"] = method[:-len("-direct")], "direct"
    elif method.partition("-")[2] in SCHEMES:
        method, _, kw["scheme"] = method.partition("-")
    elif method.endswith(("-projected", "-projected-bars")):
        method, _, kind = method.partition("-")
        kw["preconditioner"] = kind
    return method, kw


#: Look of each run in every diagram: (colour, marker), fixed per run name so that a run
#: looks the same in every figure; colours are tab20's, markers all different.
STYLES = {
    "newton/cholmod": ("tab:blue", "o"),
    "newton-exact/cholmod": ("#aec7e8", "s"),
    "newton-projected/cholmod": ("tab:gray", "d"),
    "newton-projected-bars/cholmod": ("#c7c7c7", "H"),
    "newton/krylov": ("tab:cyan", "^"),
    "newton-exact/krylov": ("#9edae5", "v"),
    "newton/scipy": ("tab:purple", "D"),
    "plbfgs/cholmod": ("tab:pink", "P"),
    "flow/cholmod": ("tab:red", "X"),
    "flow-direct/cholmod": ("#ff9896", "*"),
    "flow-euler/cholmod": ("#c5b0d5", "8"),
    "flow-rodas3/cholmod": ("#dbdb8d", "1"),
    "flow/krylov": ("tab:orange", "<"),
    "flow/scipy": ("tab:brown", ">"),
    "lbfgs": ("tab:green", "h"),
    "fire": ("tab:olive", "p"),
}


def style(run):
    """``(colour, marker)`` of a run in the diagrams (:data:`STYLES`).

    Examples
    --------
    >>> style("flow/cholmod")
    ('tab:red', 'X')
    """
    return STYLES[run]


#: Position errors (units of a) of the table.
TARGETS = (1e-4, 1e-8, 1e-12)
CSV_COLUMNS = ("scene", "run", "sample", "iteration", "time_s", "energy", "energy_error",
               "position_error", "grad_norm", "measured_against")

#: The scenes that come with springfem (``springfem/bench/scenes/<name>.toml``), by name.
SCENES = importlib.resources.files("springfem.bench") / "scenes"
#: The scenes measured when none is given.
DEFAULT_SCENES = ("puckered-7x7-shape", "random-8x8-relax", "random-100x100-relax",
                  "random-316x316-relax")
#: The scene of ``--quick``.
QUICK_SCENES = ("random-5x5-relax",)


def packaged_scene(name):
    """The scene ``name`` of :data:`SCENES` as parsed from its TOML file (a dict).

    Examples
    --------
    >>> packaged_scene("random-8x8-relax")["lattice"]["rows"]
    8
    """
    return tomllib.loads((SCENES / f"{name}.toml").read_text(encoding="utf-8"))


def packaged_scenes():
    """Names of the scenes that come with springfem, sorted."""
    return sorted(p.name[:-len(".toml")] for p in SCENES.iterdir() if p.name.endswith(".toml"))


def add_arguments(parser):
    """Add the options of ``springfem bench precision`` to ``parser``."""
    parser.add_argument("scenes", nargs="*", metavar="SCENE",
                        help="scene TOML files (relax or shape protocol), or names of the "
                             "scenes that come with springfem (" + ", ".join(DEFAULT_SCENES) +
                             "); default: those four")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--runs", nargs="+", default=list(RUNS), choices=RUNS, metavar="RUN",
                        help=f"solver/backend runs (default all: {' '.join(RUNS)})")
    parser.add_argument("--budget", type=float, default=None,
                        help="wall-time budget per run, seconds (default 300; 20 with "
                             "--quick)")
    parser.add_argument("--reference-budget", type=float, default=None,
                        help="wall-time budget of the reference run, which is also the "
                             "newton-exact/cholmod run (default --budget)")
    parser.add_argument("--scipy-max", type=int, default=2500,
                        help="largest number of nodes for the scipy backend (default 2500)")
    parser.add_argument("--same-tol", type=float, default=1e-3,
                        help="a run ending further than this (units of a) from x* is in a "
                             "different minimum (default 1e-3)")
    parser.add_argument("--quick", action="store_true",
                        help="one scene, a 5 x 5 random sheet (a smoke run); each run's "
                             "--budget is then 20 s unless given")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    parser.add_argument("--quiet", action="store_true", help="no progress line")


# ------------------------------------------------------------------------------ scenes


def prepare(scene):
    """(model, constraints, x0, info) of the relaxation a scene benchmarks.

    A relax scene benchmarks its relaxation from ``build``'s start; a shape scene the
    shaped relaxation step: the sheet relaxed flat (with the scene's solver), wrapped on the
    goal cylinder, is the start.
    """
    s = load_scene(scene)
    kind = s["protocol"]["type"]
    if kind == "relax":
        lat, model, cons, x0 = build(s)
        return model, cons, np.asarray(x0, dtype=float), {"protocol": "relax"}
    if kind != "shape":
        raise ValueError(f"scene protocol must be 'relax' or 'shape', got {kind!r}")
    lat, model, flat = relaxed_flat(
        build_lattice(s), **bending_options(s), edge_springs=s["energy"]["edge_springs"],
        noise=s["start"]["noise"], seed=s["start"]["seed"], relax_options=relax_options(s))
    p = s["protocol"]
    x0, goal = goal_start(lat, flat.x, p["surface"], angle=p.get("angle"),
                          curvature=p.get("curvature"))
    return model, None, x0, {"protocol": "shape", "flat_converged": bool(flat.converged),
                             "R": None if goal["R"] is None else float(goal["R"])}


# ------------------------------------------------------------------------------ runs


def _relax_run(model, cons, x0, run, recorder, gtol):
    """Relax with one ``method/backend``; returns (RelaxResult, total seconds)."""
    method, kw = run_options(run)
    maxiter = {"newton": 100_000, "flow": 100_000}.get(method)
    recorder.start()
    res = relax(model, x0, method=method, constraints=cons, gtol=gtol, maxiter=maxiter,
                callback=recorder, **kw)
    return res, recorder.elapsed()


def reference_minimum(model, cons, x0, budget, callback=None, perturb=1e-8, seed=0):
    """x* by newton-exact/cholmod to the round-off floor, and the floor of position errors.

    Returns
    -------
    dict
        ``x`` (N, 3), ``energy``, ``grad_norm``, ``converged`` (within the budget, the
        gradient max-norm reached 1e-14 k a, or stopped improving below 1e-11), ``time_s``,
        ``status``, ``result`` and ``recorder`` (the run, reused as the newton-exact/cholmod
        curve: the same computation), and ``floor``: the aligned rms distance between x* and
        x* perturbed by ``perturb`` a and polished the same way (what round-off leaves
        undetermined in x*; NaN when x* did not converge), with ``floor_energy`` (the
        polished point's energy difference to x*) and ``floor_grad_norm`` (its gradient
        max-norm).
    """
    rec = Recorder(budget, patience=4, callback=callback)
    res, t = _relax_run(model, cons, x0, reference_run(), rec, 1e-14)
    x = np.asarray(res.x, dtype=float)
    converged = ((res.status == 0 or (rec.at_floor and res.grad_norm <= 1e-11))
                 and not rec.over_budget)
    floor = floor_energy = floor_grad = np.nan
    if converged:
        rng = np.random.default_rng(seed)
        x_pert = x + perturb * model.lattice.a * rng.standard_normal(x.shape)
        if cons is not None:  # keep the constrained coordinates where they are
            x_pert = np.where(_free_mask(model, cons, x), x_pert, x)
        polished = relax(model, x_pert, method="newton", backend=_direct(), constraints=cons,
                         gtol=1e-14, callback=Recorder(budget, patience=4), subproblem="exact")
        floor = aligned_rms(polished.x, x) if cons is None else rms(polished.x, x)
        floor_energy = abs(float(polished.energy) - float(res.energy))
        floor_grad = float(polished.grad_norm)
    return {"x": x, "energy": float(res.energy), "grad_norm": float(res.grad_norm),
            "converged": bool(converged), "time_s": t, "status": int(res.status),
            "nit": int(res.nit), "floor": float(floor), "floor_energy": float(floor_energy),
            "floor_grad_norm": floor_grad,
            "result": res, "recorder": rec}


def _free_mask(model, cons, x):
    free = np.zeros(x.size, dtype=bool)
    free[Problem(model, x, cons).free_dofs] = True
    return free.reshape(x.shape)


def _which_minimum(model, cons, res, run, minima, args, dist):
    """(label, x, E) of the minimum a run ended in; polishes and adds a new one if needed."""
    for m in minima:
        if dist(res.x, m["x"]) <= args.same_tol:
            return m["label"], m["x"], m["energy"]
    polished = relax(model, res.x, method="newton", backend=_direct(), constraints=cons,
                     gtol=1e-14, callback=Recorder(args.budget, patience=4), subproblem="exact")
    label = f"{chr(ord('A') + len(minima))} (from {run})"
    minima.append({"label": label, "x": np.asarray(polished.x), "energy": polished.energy,
                   "grad_norm": float(polished.grad_norm)})
    return label, minima[-1]["x"], minima[-1]["energy"]


def _one_run(model, cons, x0, run, ref, args, callback, minima):
    """Relax with one run and measure it; returns (summary, measurements or None)."""
    if run == reference_run():  # the reference run is this computation: reuse it
        rec, res, t = ref["recorder"], ref["result"], ref["time_s"]
    else:
        lagged = run_options(run)[0] in ("newton", "flow", "plbfgs")
        rec = Recorder(args.budget, patience=6 if lagged else None, callback=callback)
        try:
            res, t = _relax_run(model, cons, x0, run, rec, 1e-14)
        except Exception as err:  # a solver failure is a measured outcome, not a crash
            return {"run": run, "error": f"{type(err).__name__}: {err}"}, None
    final = ((t, rec.calls + 1, float(res.energy), float(res.grad_norm)), np.asarray(res.x))
    rows, xs = rec.samples(final)
    align = cons is None
    dist = aligned_rms if align else rms
    end_err = dist(res.x, ref["x"]) if ref["converged"] else np.nan
    if not ref["converged"]:
        against, x_against, E_against = "none (no reference)", None, np.nan
    else:
        against, x_against, E_against = _which_minimum(model, cons, res, run, minima,
                                                       args, dist)
    m = measure(rows, xs, x_against, E_against, align=align)
    summary = {
        "run": run, "time_s": t, "nit": int(res.nit), "nfactor": int(res.get("nfactor", 0)),
        "status": int(res.status), "message": str(res.message),
        "grad_norm": float(res.grad_norm), "energy": float(res.energy),
        "over_budget": bool(rec.over_budget), "at_floor": bool(rec.at_floor),
        "end_distance_to_reference": float(end_err), "measured_against": against,
        "samples": len(rows),
        "reached": {f"{e:g}": time_to(m["time_s"], m["position_error"], e) for e in TARGETS},
        "final_position_error": float(m["position_error"][-1]),
    }
    return summary, m


# ------------------------------------------------------------------------------ output


def _write_csv(path, scene_name, run, m, against):
    new = not path.exists()
    with path.open("a", newline="") as fh:
        w = csv.writer(fh)
        if new:
            w.writerow(CSV_COLUMNS)
        for i in range(len(m["time_s"])):
            w.writerow([scene_name, run, i, int(m["iteration"][i]), f"{m['time_s'][i]:.6g}",
                        f"{m['energy'][i]:.17g}", f"{m['energy_error'][i]:.6e}",
                        f"{m['position_error'][i]:.6e}", f"{m['grad_norm'][i]:.6e}", against])


def _plots(out, scene_name, curves, ref):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = {}
    labels = {"position_error": "position error ||x - x*|| / sqrt(N) (a)",
              "energy_error": "energy error |E - E*| (k a^2)",
              "grad_norm": "gradient max-norm (k a)"}
    names = {"position_error": "position", "energy_error": "energy", "grad_norm": "gradient"}
    if not ref["converged"] and curves:  # no reference: energy above the lowest one seen
        low = min(float(np.min(m["energy"])) for m, _ in curves.values())
        curves = {run: ({**m, "energy_error": m["energy"] - low}, a)
                  for run, (m, a) in curves.items()}
        labels["energy_error"] = f"E - {low:.10g} (lowest energy any run reached) (k a^2)"
    for key, label in labels.items():
        if key == "position_error" and not ref["converged"]:
            continue  # no reference: no position error
        fig, ax = plt.subplots(figsize=(6.4, 4.4))
        for run, (m, against) in curves.items():
            y = np.abs(m[key])
            t = np.maximum(m["time_s"], 1e-4)
            ok = y > 0
            other = not (against.startswith("A") or against.startswith("none"))
            ls = "--" if other else "-"
            name = f"{run} (minimum {against[0]})" if other else run
            colour, marker = style(run)
            ax.loglog(t[ok], y[ok], ls, color=colour, marker=marker, markersize=4,
                      markevery=max(1, int(ok.sum()) // 12), label=name)
        if key == "position_error" and ref["floor"] > 0:
            ax.axhline(ref["floor"], color="grey", lw=0.8, ls=":", label="reference floor")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(label)
        ax.set_title(scene_name, fontsize=10)
        ax.grid(True, which="major", lw=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"{scene_name}-{names[key]}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files[key] = str(path)
    return files


def table(scene_name, n_nodes, summaries, ref, budget, minima=()):
    """Markdown table: time to position error 1e-4 / 1e-8 / 1e-12 and ratio to the fastest.

    ``minima``: the dicts of the minima found (label, energy, distance_to_reference), listed
    under the table.
    """
    keys = [f"{e:g}" for e in TARGETS]
    ok = [s for s in summaries if "error" not in s]
    best = {}
    for k in keys:
        for s in ok:
            t, g = s["reached"][k], s["measured_against"]
            if t is not None:
                best[g, k] = min(t, best.get((g, k), np.inf))
    head = "| run | " + " | ".join(f"t({k}) s | ratio" for k in keys) + \
        " | end E | end |g| | end error | minimum | stop |"
    lines = [f"**{scene_name}** ({n_nodes} nodes; reference: |g| = {ref['grad_norm']:.1e}, "
             f"converged = {ref['converged']}, floor = {ref['floor']:.1e} a, "
             f"{ref['time_s']:.3g} s)", "", head, "|" + "---|" * (2 * len(keys) + 6)]
    for s in summaries:
        if "error" in s:
            lines.append(f"| {s['run']} | failed: {s['error']} |")
            continue
        cells = []
        for k in keys:
            t = s["reached"][k]
            if t is None:
                if not ref["converged"]:
                    text = "no reference"
                elif float(k) < ref["floor"]:
                    text = "below floor"
                else:
                    text = f"> {s['time_s']:.3g} (budget)" if s["over_budget"] else "not reached"
                cells += [text, "-"]
            else:
                b = best.get((s["measured_against"], k))
                r = t / b if b else None
                cells += [f"{t:.3g}", "-" if r is None else f"{r:.3g}"]
        stop = "budget" if s["over_budget"] else ("floor" if s["at_floor"] else
                                                   s["message"].split(":")[0].split(" (")[0])
        lines.append(f"| {s['run']} | " + " | ".join(cells) + f" | {s['energy']:.10g} | "
                     f"{s['grad_norm']:.1e} | "
                     f"{s['end_distance_to_reference']:.1e} | {s['measured_against']} | "
                     f"{stop} |")
    for m in minima if ref["converged"] else ():
        lines.append(f"\nMinimum {m['label']}: E = {m['energy']:.15g}, |g| = "
                     f"{m['grad_norm']:.1e}, {m['distance_to_reference']:.2e} a from A.")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ driver


def _scenes(args):
    if args.quick:
        return {name: packaged_scene(name) for name in QUICK_SCENES}
    if not args.scenes:
        return {name: packaged_scene(name) for name in DEFAULT_SCENES}
    out = {}
    for path in args.scenes:
        if not Path(path).exists() and path in packaged_scenes():
            out[path] = packaged_scene(path)
        else:
            out[Path(path).stem] = load_scene(path)
    return out


def bench_scene(name, scene, args, out, callback_factory=None):
    """Run every applicable solver on one scene; write its CSV rows and plots.

    Returns
    -------
    dict
        ``scene``, ``n_nodes``, ``reference`` (without x), ``runs`` (summaries), ``table``
        (markdown), ``plots``.
    """
    model, cons, x0, info = prepare(scene)
    n = model.lattice.n_nodes
    mk = callback_factory or (lambda label: None)
    ref_budget = args.reference_budget or args.budget
    ref = reference_minimum(model, cons, x0, ref_budget, callback=mk(f"{name} reference"))
    curves, summaries = {}, []
    minima = [{"label": "A (reference)", "x": ref["x"], "energy": ref["energy"],
               "grad_norm": ref["grad_norm"]}]
    for run in args.runs:
        if "scipy" in run and n > args.scipy_max:
            continue
        if "cholmod" in run and not have_cholmod():
            continue  # measured only where CHOLMOD is installed
        summary, m = _one_run(model, cons, x0, run, ref, args, mk(f"{name} {run}"), minima)
        summaries.append(summary)
        if m is not None:
            curves[run] = (m, summary["measured_against"])
            _write_csv(out / "precision.csv", name, run, m, summary["measured_against"])
    plots = {} if args.no_plots else _plots(out, name, curves, ref)
    ref_out = {k: v for k, v in ref.items() if k not in ("x", "result", "recorder")}
    ref_out["minima"] = [{"label": mm["label"], "energy": mm["energy"],
                          "grad_norm": mm["grad_norm"],
                          "distance_to_reference": aligned_rms(mm["x"], ref["x"])
                          if cons is None else rms(mm["x"], ref["x"])} for mm in minima]
    return {"scene": name, "n_nodes": n, "info": info, "reference": ref_out,
            "runs": summaries, "budget_s": args.budget,
            "table": table(name, n, summaries, ref, args.budget, ref_out["minima"]),
            "plots": plots}


def run(args):
    """``springfem bench precision``: returns 0 (ok), 1 (a reference failed) or 2 (input)."""
    if args.budget is None:  # an explicit budget holds with --quick too
        args.budget = 20.0 if args.quick else 300.0
    if args.budget <= 0 or not math.isfinite(args.budget):
        print("springfem: error: --budget must be a positive number of seconds",
              file=sys.stderr)
        return 2
    try:
        scenes = _scenes(args)
    except (SceneError, OSError) as err:
        print(f"springfem: error: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / "precision.csv"
    if csv_path.exists():
        csv_path.unlink()
    _warm_up()
    results, status = [], 0

    def factory(label):  # a live line on a terminal only: no lines in a benchmark's log
        return Progress(quiet=args.quiet or not sys.stderr.isatty(), label=label)

    for name, scene in scenes.items():
        r = bench_scene(name, scene, args, out, factory)
        status = status or (0 if r["reference"]["converged"] else 1)
        results.append(r)
        print(r["table"] + "\n", flush=True)
    load = os.getloadavg()
    meta = {"load_average": load, "budget_s": args.budget, "cpu_count": os.cpu_count()}
    (out / "precision.json").write_text(json.dumps({"meta": meta, "scenes": results},
                                                   indent=1))
    md = [f"At the end: {host.describe()}; budget {args.budget:g} s per run.", ""]
    md += [r["table"] + "\n" for r in results]
    (out / "precision.md").write_text("\n".join(md))
    return status


def _warm_up():
    """Run every solver once on a 3 x 3 sheet before any clock starts (imports, first calls)."""
    lat = springfem.lattices.random(3, 3, seed=0)
    model = springfem.Model(lat, bending="paper")
    for r in RUNS:
        method, kw = run_options(r)
        if kw.get("backend") == "cholmod" and not have_cholmod():
            continue
        springfem.relax(model, lat.points + 1e-3, method=method, maxiter=50, **kw)
