"""Shaping experiments: ``eta-size``, ``puckered-variants``, ``random-ensemble``, ``minimisers``.

Every realisation is one run of :func:`springfem.protocols.shape.shape` (paper bending, edge
springs of stiffness ratio 0.1, flat start with 1e-3 a of seeded noise) by :func:`shape_task`,
a picklable top-level function of one parameter dict, mapped over the ensemble by
:func:`springfem.runs.ensemble.run`. eta depends on which minimum the relaxations find, so each
group is an ensemble over start seeds (``seed``) and, for random sheets, lattice seeds
(``lattice_seed``), relaxed by the gradient flow unless a minimiser is named.
"""

from __future__ import annotations

import numpy as np

from springfem import io, lattices
from springfem.protocols import eta
from springfem.protocols.shape import shape
from springfem.reproduce._plot import figure, label_axes
from springfem.reproduce._report import (
    Report,
    convergence_notes,
    markdown_table,
    timed,
    write_outputs,
)
from springfem.runs import ensemble

__all__ = ["shape_task", "SHEETS", "MINIMISERS", "eta_size", "puckered_variants",
           "random_ensemble", "minimisers"]

#: Sheet name -> (label, builder(n, lattice_seed)).
SHEETS = {
    "random": ("random", lambda n, s: lattices.random(n, n, seed=s)),
    "puckered": ("puckered a_m 1.05, a_l 1.15", lambda n, s: lattices.puckered(n, n)),
    "puckered_symmetric": ("puckered a_m = a_l = 1.1",
                           lambda n, s: lattices.puckered_symmetric(n, n)),
    "puckered_equal": ("puckered all equal", lambda n, s: lattices.puckered_equal(n, n)),
}

#: Minimiser label -> (method, options of springfem.relax). The two Newton settings differ
#: only in the trust region: steps capped at 0.1 a (Euclidean over all unknowns) or a first
#: radius of 10 a.
MINIMISERS = {
    "flow": ("flow", {}),
    "newton r0.1": ("newton", {"radius": 0.1, "max_radius": 0.1}),
    "newton r10": ("newton", {"radius": 10.0}),
    "lbfgs": ("lbfgs", {}),
    "fire": ("fire", {}),
}

ANGLE = 1.5 * np.pi
EDGE = 0.1

#: The four readings of eta (``eta_<distance>_<fit>``): nearest or corresponding distance,
#: least-squares (``lsq``) or sum fit; ``eta`` itself is the first, nearest + least-squares.
ETA_READINGS = {f"eta_{d}_{'lsq' if f == 'least-squares' else f}": (d, f)
                for d in eta.ETA_DISTANCES for f in eta.ETA_FITS}


def eta_readings(r):
    """eta of one shaped sheet (a :func:`shape` result, cylinder) in all four readings."""
    rows = np.asarray(r["lattice"].point_data["row"])
    return {key: float(eta.eta(r["x"], r["x_flat"], rows, r["R"], r["angle"],
                               distance=d, fit=f)["eta"])
            for key, (d, f) in ETA_READINGS.items()}


def shape_task(params):
    """Shape one sheet and measure eta (an ensemble task: top-level and picklable).

    Parameters
    ----------
    params : dict
        ``sheet`` (a key of :data:`SHEETS`), ``n`` (rows = cols), ``seed`` (start noise),
        optional ``lattice_seed`` (random sheets, default 0), ``angle`` (rad, default
        3 pi / 2), ``edge_springs`` (default 0.1), ``method`` (default ``"flow"``),
        ``options`` (dict of further :func:`springfem.relax` options), ``readings`` (default
        False: also eta in the four readings of :data:`ETA_READINGS`).

    Returns
    -------
    dict
        ``eta``, ``energy``, ``energy_flat`` (k a^2), ``nit``, ``converged``, ``R`` (a),
        ``time_s``, with ``readings`` the keys of :data:`ETA_READINGS`; for plots and files
        ``_lattice`` (with edge springs), ``_x`` and ``_x_flat`` (N, 3), ``_profile`` and
        ``_profile0`` (n_rows, 2): the aligned x-averaged (y, z) profiles of the shaped and
        flat sheets in units of R.
    """
    _, build = SHEETS[params["sheet"]]
    angle = params.get("angle", ANGLE)
    lat = build(int(params["n"]), int(params.get("lattice_seed", 0)))
    r = shape(lat, angle=angle, edge_springs=params.get("edge_springs", EDGE),
              seed=int(params["seed"]), method=params.get("method", "flow"),
              **params.get("options", {}))
    prof = [r["profile"] / r["R"], r["profile0"] / r["R"]]  # aligned while computing eta
    return {"eta": r["eta"], **(eta_readings(r) if params.get("readings") else {}),
            "energy": float(r["energy"]), "energy_flat": float(r["energy_flat"]),
            "nit": r["nit"], "converged": r["converged"], "R": r["R"],
            "time_s": r["time_s"], "_lattice": r["lattice"], "_x": r["x"],
            "_x_flat": r["x_flat"], "_profile": prof[0], "_profile0": prof[1]}


def _run(params, executor, callback):
    return ensemble.run(shape_task, params, executor=executor, callback=callback)


def _summary(rows, by=("sheet", "n"), extra=()):
    out = ensemble.summarise(rows, by=by, values=["eta", *extra, "time_s"])
    for s in out:
        members = [r for r in rows if all(r[k] == s[k] for k in by)]
        s["converged"] = sum(bool(r["converged"]) for r in members)
    return out


ETA_COLUMNS = [("eta mean", "eta_mean"), ("SE", "eta_se"), ("std", "eta_std"),
               ("min", "eta_min"), ("max", "eta_max")]


def _label(s):
    return SHEETS[s["sheet"]][0]


def _notes(rows):
    return convergence_notes(rows, "relaxations did not converge")


def _write_first_vtu(rows, by, folder):
    """The shaped sheet of the first realisation of each group, as VTU."""
    files, seen = [], set()
    for r in rows:
        key = tuple(r[k] for k in by)
        if key in seen:
            continue
        seen.add(key)
        stem = "-".join(str(v).replace(" ", "_") for v in key)
        files.append(io.write_vtu(folder / f"{stem}.vtu", r["_lattice"], r["_x"],
                                  reference=r["_x_flat"]))
    return files


def _eta_report(name, title, out_dir, rows, summary, columns, plot, vtu_by):
    """Report of a shaping ensemble: CSVs, figure, first VTU per group, eta table."""
    files = write_outputs(out_dir, name, rows, summary, plot=plot)
    files += _write_first_vtu(rows, vtu_by, out_dir / "vtu")
    table = markdown_table(summary, [("sheet", _label), *columns, ("converged", "converged")])
    return Report(name, title, rows, summary, table, files, _notes(rows))


# -- eta-size ------------------------------------------------------------------------------


def _eta_size_params(quick):
    if quick:
        params = (ensemble.grid(sheet=["random"], n=[4, 6], lattice_seed=[0, 1], seed=[0])
                  + ensemble.grid(sheet=["puckered"], n=[4, 7], seed=[0]))
    else:
        params = (ensemble.grid(sheet=["random"], n=[4, 6, 8, 10, 12], lattice_seed=range(4),
                                seed=range(2))
                  + ensemble.grid(sheet=["puckered"], n=[4, 7, 10, 13], seed=range(4)))
    return [{**p, "readings": True} for p in params]


def _reading_columns():
    """Mean (SE) of the three other readings of eta, for the eta-size table."""
    def cell(key):
        def text(s):
            se = s[key + "_se"]
            return f"{s[key + '_mean']:.4g} ({se:.2g})" if np.isfinite(se) else \
                f"{s[key + '_mean']:.4g} (-)"
        return text

    return [(f"eta {d}, {f}: mean (SE)", cell(key)) for key, (d, f) in ETA_READINGS.items()
            if key != "eta_nearest_lsq"]


@figure
def _plot_eta_size(plt, summary, by_method=False):
    fig, ax = plt.subplots(figsize=(6, 4))
    key = "minimiser" if by_method else "sheet"
    for k in dict.fromkeys(s[key] for s in summary):
        for sheet in dict.fromkeys(s["sheet"] for s in summary):
            g = [s for s in summary if s[key] == k and s["sheet"] == sheet]
            if not g:
                continue
            n = np.array([s["n"] for s in g])
            m = np.array([s["eta_mean"] for s in g])
            se = np.nan_to_num([s["eta_se"] for s in g])
            lo, hi = np.array([s["eta_min"] for s in g]), np.array([s["eta_max"] for s in g])
            label = f"{k}: {sheet}" if by_method else SHEETS[sheet][0]
            line = ax.errorbar(n, m, yerr=se, marker="o", capsize=3, label=label)
            if not by_method:
                ax.fill_between(n, lo, hi, alpha=0.15, color=line[0].get_color())
    ax.set_yscale("log")
    label_axes(ax, "n (n x n sheet)", "eta (0: keeps the cylinder, 1: flat)",
               "eta on a 3 pi / 2 cylinder: mean +- SE, band min..max")
    return fig


@timed
def eta_size(out_dir, *, quick=False, executor=None, callback=None):
    """eta against sheet size n for random and puckered sheets (both with edge springs)."""
    rows = _run(_eta_size_params(quick), executor, callback)
    summary = _summary(rows, extra=list(ETA_READINGS))
    report = _eta_report("eta-size", "eta vs n, random (lattice seeds x start seeds) and "
                         "puckered (start seeds) sheets, edge springs 0.1, paper bending, "
                         "3 pi / 2 cylinder, gradient flow", out_dir, rows, summary,
                         [("n", "n"), ("runs", "count"), *ETA_COLUMNS, *_reading_columns()],
                         lambda path: _plot_eta_size(path, summary), ("sheet", "n"))
    report.notes.append("eta (the headline columns): nearest point of the goal arc, "
                        "least-squares alignment (= eta_nearest_lsq in the CSV); the other "
                        "readings: the distance to the corresponding arc point (where the row "
                        "was wrapped) and/or the alignment minimising sum Z_i (sum); every "
                        "reading is sum Z_i^2 / sum Z0_i^2")
    return report


# -- puckered-variants ---------------------------------------------------------------------

VARIANTS = ("puckered", "puckered_symmetric", "puckered_equal")


def _variants_params(quick):
    return ensemble.grid(sheet=list(VARIANTS), n=[7], seed=range(1 if quick else 8))


@figure
def _plot_variants(plt, rows):
    first = [next(r for r in rows if r["sheet"] == v) for v in VARIANTS]
    fig = plt.figure(figsize=(11, 6.5))
    for k, r in enumerate(first):
        ax = fig.add_subplot(2, 3, k + 1, projection="3d")
        x = r["_x"]
        ax.plot_trisurf(x[:, 0], x[:, 1], x[:, 2], triangles=r["_lattice"].triangles,
                        cmap="viridis", linewidth=0.2, edgecolor="k")
        ax.set_title(f"{SHEETS[r['sheet']][0]}\neta = {r['eta']:.3g} (seed {r['seed']})",
                     fontsize=9)
        ax.view_init(elev=10, azim=0)
        ax.set_axis_off()
        ax2 = fig.add_subplot(2, 3, k + 4)
        phi = np.linspace(-ANGLE / 2, ANGLE / 2, 200)
        ax2.plot(np.sin(phi), -np.cos(phi), "k--", lw=1, label="goal arc")
        for rr in (rr for rr in rows if rr["sheet"] == r["sheet"]):
            ax2.plot(*rr["_profile"].T, "-", lw=1, alpha=0.6)
        ax2.plot(*r["_profile0"].T, "r:", lw=1, label="flat sheet")
        ax2.set_aspect("equal")
        ax2.set_title("x-averaged profiles (units of R), all seeds", fontsize=8)
        ax2.legend(fontsize=7)
    return fig


@timed
def puckered_variants(out_dir, *, quick=False, executor=None, callback=None):
    """7 x 7 puckered sheets with three, two and one rest length on the 3 pi / 2 cylinder."""
    rows = _run(_variants_params(quick), executor, callback)
    return _eta_report("puckered-variants", "7 x 7 puckered: three lengths, a_m = a_l = 1.1, "
                       "all equal; edge springs 0.1, paper bending, 3 pi / 2 cylinder, "
                       "gradient flow, start seeds", out_dir, rows, _summary(rows),
                       [("runs", "count"), *ETA_COLUMNS],
                       lambda path: _plot_variants(path, rows), ("sheet",))


# -- random-ensemble -----------------------------------------------------------------------


def _ensemble_params(quick):
    if quick:
        return ensemble.grid(sheet=["random"], n=[6], lattice_seed=range(4), seed=[0],
                             angle=[np.pi])
    return ensemble.grid(sheet=["random"], n=[8], lattice_seed=range(15), seed=range(2),
                         angle=[np.pi])


@figure
def _plot_profiles(plt, rows):
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    phi = np.linspace(-np.pi / 2, np.pi / 2, 200)
    ax.plot(np.sin(phi), -np.cos(phi), "k--", lw=1.5, label="goal: half cylinder")
    cmap = plt.get_cmap("viridis")
    etas = np.array([r["eta"] for r in rows])
    span = max(float(np.ptp(etas)), 1e-12)
    for r in rows:
        ax.plot(*r["_profile"].T, "-", lw=1, color=cmap((r["eta"] - etas.min()) / span),
                alpha=0.8)
    ax.plot(*rows[0]["_profile0"].T, "r:", lw=1, label="a relaxed flat sheet")
    ax.set_aspect("equal")
    n_lat = len({r["lattice_seed"] for r in rows})
    label_axes(ax, "y / R", "z / R", f"{n_lat} random sheets x {len(rows) // n_lat} start "
               f"seeds, x-averaged profiles\n(colour: eta from {etas.min():.3g} to "
               f"{etas.max():.3g})", title_size=9)
    return fig


@timed
def random_ensemble(out_dir, *, quick=False, executor=None, callback=None):
    """Random sheets (15 lattice seeds x 2 start seeds, 8 x 8) shaped as a half cylinder."""
    rows = _run(_ensemble_params(quick), executor, callback)
    summary = _summary(rows)
    for s in summary:
        s["eta_var"] = s["eta_std"] ** 2
    # Realisation-to-realisation spread from the lattice alone: means over start seeds.
    per_lattice = ensemble.summarise(rows, by=["lattice_seed"], values=["eta"])
    between = ensemble.stats([p["eta_mean"] for p in per_lattice])
    for s in summary:
        s["lattice_std"] = between["std"]
    return _eta_report("random-ensemble", f"{len(per_lattice)} random sheets x start seeds "
                       "shaped as a half cylinder (angle pi), edge springs 0.1, paper bending, "
                       "gradient flow", out_dir, rows, summary,
                       [("n", "n"), ("runs", "count"), *ETA_COLUMNS, ("variance", "eta_var"),
                        ("std of lattice means", "lattice_std")],
                       lambda path: _plot_profiles(path, rows), ("sheet", "n"))


# -- minimisers ----------------------------------------------------------------------------


def _minimiser_params(quick):
    if quick:
        base = (ensemble.grid(sheet=["random"], n=[4, 5], lattice_seed=[0], seed=[0])
                + ensemble.grid(sheet=["puckered"], n=[7], seed=[0]))
    else:
        # Fewer sizes and seeds than eta-size: lbfgs and fire cost 5-20x the flow.
        base = (ensemble.grid(sheet=["random"], n=[4, 8, 12], lattice_seed=[0, 1], seed=[0])
                + ensemble.grid(sheet=["puckered"], n=[4, 7, 10, 13], seed=[0])
                + ensemble.grid(sheet=["puckered_symmetric", "puckered_equal"], n=[7],
                                seed=[0]))
    # lbfgs and fire converge slowly to round-off: every minimiser stops at 1e-8 k a here.
    return [{**p, "minimiser": m, "method": MINIMISERS[m][0],
             "options": {**MINIMISERS[m][1], "gtol": 1e-8}} for p in base for m in MINIMISERS]


def _realisation(r):
    return (r["sheet"], r["n"], r.get("lattice_seed", 0), r["seed"])


def _dependence(rows):
    """Per sheet and size: mean eta per minimiser, their spread, and how often each lands
    elsewhere than the flow (relative energy difference above 1e-6)."""
    flow = {_realisation(r): r for r in rows if r["minimiser"] == "flow"}
    out = []
    for key in dict.fromkeys((r["sheet"], r["n"]) for r in rows):
        g = [r for r in rows if (r["sheet"], r["n"]) == key]
        entry = {"sheet": key[0], "n": key[1], "realisations": len(g) // len(MINIMISERS)}
        means = []
        moved = 0
        for m in MINIMISERS:
            gm = [r for r in g if r["minimiser"] == m]
            entry[m] = ensemble.stats([r["eta"] for r in gm])["mean"]
            means.append(entry[m])
            for r in gm:
                ref = flow[_realisation(r)]
                moved += abs(r["energy"] - ref["energy"]) > 1e-6 * abs(ref["energy"])
        entry["spread"] = float(np.nanmax(means) - np.nanmin(means))
        entry["ratio"] = float(np.nanmax(means) / np.nanmin(means))
        entry["other_minimum"] = f"{moved}/{len(g) - entry['realisations']}"
        out.append(entry)
    return out


@timed
def minimisers(out_dir, *, quick=False, executor=None, callback=None):
    """The eta-size and puckered-variants ensembles once per minimiser."""
    rows = _run(_minimiser_params(quick), executor, callback)
    for r in rows:
        del r["options"]
    summary = _summary(rows, by=("sheet", "n", "minimiser"))
    dependence = _dependence(rows)
    shown = [s for s in summary if s["sheet"] in ("random", "puckered")]
    files = write_outputs(out_dir, "minimisers", rows, summary,
                          tables={"dependence": dependence},
                          plot=lambda path: _plot_eta_size(path, shown, by_method=True))
    cols = [("sheet", _label), ("n", "n"), ("runs", "realisations"),
            *[(f"eta {m}", m) for m in MINIMISERS], ("max - min", "spread"),
            ("max / min", "ratio"), ("other minimum than flow", "other_minimum")]
    table = markdown_table(dependence, cols, digits=3)
    table += "\n\n" + markdown_table(summary, [("sheet", _label), ("n", "n"),
                                               ("minimiser", "minimiser"), ("runs", "count"),
                                               *ETA_COLUMNS, ("time_s mean", "time_s_mean"),
                                               ("converged", "converged")], digits=3)
    notes = _notes(rows) + ["every minimiser stops at gradient max-norm 1e-8 k a; 'other "
                            "minimum': runs whose shaped energy differs from the flow's on "
                            "the same realisation by more than 1e-6 (relative)"]
    return Report("minimisers", "eta-size and puckered-variants ensembles (reduced seeds) "
                  "once per minimiser: " + ", ".join(MINIMISERS), rows, summary, table, files,
                  notes)
