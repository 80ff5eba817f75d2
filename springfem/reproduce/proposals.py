"""The study's proposals, tested: ``scalability``, ``weak-curvature``, ``compound``.

The study finds that a sheet's memory of a shape fades as it grows and proposes three
remedies it did not test: hierarchical frustration, lower pyramids, and fold lines for
compound curvature (docs/model.md, "Lattices that keep their shape at larger sizes"). Each
realisation here is one run of :func:`springfem.protocols.shape.shape` (paper bending, edge
springs 0.1, flat start with 1e-3 a of seeded noise, the gradient flow) by
:func:`proposal_task`, mapped over start seeds (and lattice seeds of random sheets) by
:func:`springfem.runs.ensemble.run`, and quoted as ensemble means with their standard error.

- ``scalability``: eta against the sheet side n for every family of :data:`SHEETS`, in two
  readings of "the same goal": the study's fixed angle (3 pi / 2, so the imposed curvature
  falls as 1 / n) and a fixed curvature per lattice spacing (the angle grows with n; the
  curvature is the one that makes the largest sheet span 3 pi / 2). Also the relaxed flat
  sheet's rms thickness over its width.
- ``weak-curvature``: eta against the cylinder's angle for pyramids of three heights.
- ``compound``: sphere caps and saddles of several curvatures, with and without fold lines.
"""

from __future__ import annotations

import numpy as np

from springfem import lattices
from springfem.analysis.geometry import apex_heights, rms_thickness
from springfem.energy.terms import default_C
from springfem.protocols.bistability import survey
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

__all__ = ["SHEETS", "proposal_task", "scalability", "weak_curvature", "compound",
           "cylinder_width"]

EDGE = 0.1
ANGLE = 1.5 * np.pi

#: Sheet family -> (label, builder(n, lattice_seed), random: whether lattice seeds matter).
SHEETS = {
    "random": ("random", lambda n, s: lattices.random(n, n, seed=s), True),
    "puckered": ("puckered", lambda n, s: lattices.puckered(n, n), False),
    "hier-puckered-1": ("hierarchical, 1 puckered level, ratio 3",
                        lambda n, s: lattices.hierarchical(n, n, levels=1, ratio=3), False),
    "hier-puckered-2": ("hierarchical, 2 puckered levels, ratio 3",
                        lambda n, s: lattices.hierarchical(n, n, levels=2, ratio=3), False),
    "hier-random-2": ("hierarchical, random base, 2 random levels, ratio 3",
                      lambda n, s: lattices.hierarchical(n, n, levels=2, ratio=3, base="random",
                                                         pattern="random", seed=s), True),
    "pyramids-0.5": ("lower pyramids, excess x 0.5",
                     lambda n, s: lattices.puckered_scaled(n, n, 0.5), False),
    "pyramids-0.25": ("lower pyramids, excess x 0.25",
                      lambda n, s: lattices.puckered_scaled(n, n, 0.25), False),
}

#: Fold patterns of the compound experiment, per goal surface.
FOLDS = {"sphere": "radial", "saddle": "cross"}

#: Stiffness factor of the hinges (or springs) on fold lines.
WEAKENING = 0.1

#: What the compound experiment's fold lines weaken (option ``folds`` of
#: :func:`proposal_task`).
FOLD_KINDS = ("none", "hinges", "springs")


def cylinder_width(n):
    """Width (units of a) of an n x n builder sheet across its rows: ``(n - 1) sqrt(3) / 2``,
    the length the cylinder protocol wraps by its angle."""
    return (n - 1) * np.sqrt(3.0) / 2.0


def proposal_task(params):
    """Shape one sheet of a proposed family and measure it (an ensemble task).

    Parameters
    ----------
    params : dict
        ``sheet`` (a key of :data:`SHEETS`), ``n``, ``seed`` (start noise), optional
        ``lattice_seed`` (default 0), ``surface`` (default ``"cylinder"``), ``angle`` (rad,
        cylinder; default 3 pi / 2), ``curvature`` (1 / a; sphere and saddle), ``folds``
        (:data:`FOLD_KINDS`, default ``"none"``: fold lines of weak hinges or weak springs,
        :data:`FOLDS`, :data:`WEAKENING`),
        ``survey`` (default False: also survey the relaxed flat sheet's interior nodes for
        bistability, :func:`springfem.protocols.bistability.survey`).

    Returns
    -------
    dict
        ``eta``, ``converged``, ``nit``, ``R`` (a, None for the saddle), ``thickness`` (the
        relaxed flat sheet's rms thickness over the square root of its projected area),
        ``apex_height`` (mean |height| of its apexes over their rims, a; NaN without
        apexes), ``bistable_fraction`` (of the surveyed nodes; NaN without ``survey``),
        ``time_s``.
    """
    _, build, _ = SHEETS[params["sheet"]]
    n = int(params["n"])
    lat = build(n, int(params.get("lattice_seed", 0)))
    surface = params.get("surface", "cylinder")
    goal = ({"angle": params.get("angle", ANGLE)} if surface == "cylinder"
            else {"curvature": params["curvature"]})
    C = None
    folds = params.get("folds") or "none"
    if folds not in FOLD_KINDS:
        raise ValueError(f"folds must be one of {FOLD_KINDS}, got {folds!r}")
    if folds != "none":
        lines = lattices.fold_lines(lat, FOLDS[surface])
        if folds == "hinges":
            C = default_C(1.0, lat.a) * lines.hinge_factor(WEAKENING)
        else:
            lat = lines.weaken_springs(lat, WEAKENING)
    r = shape(lat, surface=surface, edge_springs=EDGE, seed=int(params["seed"]), C=C, **goal)
    height = float("nan")
    if "apex" in lat.point_data and lat.point_data["apex"].any():
        centres, rims = lattices.apex_rims(lat)
        height = float(np.mean(np.abs(apex_heights(r["x_flat"], centres, rims))))
    fraction = float("nan")
    if params.get("survey"):
        found = survey(r["model"], r["x_flat"], method="flow")
        fraction = found["n_bistable"] / max(found["n_surveyed"], 1)
    return {"eta": float(r["eta"]), "converged": bool(r["converged"]), "nit": int(r["nit"]),
            "R": None if r["R"] is None else float(r["R"]),
            "thickness": rms_thickness(r["x_flat"], r["lattice"].triangles)[1],
            "apex_height": height, "bistable_fraction": fraction, "time_s": float(r["time_s"])}


def _seeds(sheet, realisations):
    """Start seeds, and lattice seeds for random families: ``realisations`` in all."""
    if SHEETS[sheet][2]:
        return [{"lattice_seed": k, "seed": 0} for k in range(realisations)]
    return [{"seed": k} for k in range(realisations)]


def _grid(sheets, realisations, **axes):
    params = []
    for sheet in sheets:
        for seeds in _seeds(sheet, realisations):
            for p in ensemble.grid(**axes):
                params.append({"sheet": sheet, **p, **seeds})
    return params


def _summary(rows, by):
    out = ensemble.summarise(rows, by=by, values=["eta", "thickness", "apex_height",
                                                  "bistable_fraction", "time_s"])
    for s in out:
        members = [r for r in rows if all(r[k] == s[k] for k in by)]
        s["converged"] = sum(r["converged"] for r in members)
    return out


def _ensemble_report(out_dir, name, title, rows, by, columns, plot, notes=(), decorate=None):
    """Summary by ``by`` (then ``decorate(summary)``), files, table and Report of an ensemble;
    ``plot(path, summary)`` draws its figure."""
    summary = _summary(rows, by)
    if decorate is not None:
        decorate(summary)
    files = write_outputs(out_dir, name, rows, summary,
                          plot=lambda path: plot(path, summary))
    table = markdown_table(summary, columns)
    notes = convergence_notes(rows, "relaxations did not converge") + list(notes)
    return Report(name, title, rows, summary, table, files, notes)


def _cell(key, digits=3):
    def text(s):
        if not np.isfinite(s[f"{key}_mean"]):
            return "-"
        se = s[f"{key}_se"]
        se_text = f"{se:.2g}" if np.isfinite(se) else "-"
        return f"{s[f'{key}_mean']:.{digits}g} ({se_text})"
    return text


def _label(s):
    return SHEETS[s["sheet"]][0]


def _errorbars(ax, summary, x_key, group_keys, label_of):
    for key in dict.fromkeys(tuple(s[k] for k in group_keys) for s in summary):
        g = [s for s in summary if tuple(s[k] for k in group_keys) == key]
        g.sort(key=lambda s: s[x_key])
        ax.errorbar([s[x_key] for s in g], [s["eta_mean"] for s in g],
                    yerr=np.nan_to_num([s["eta_se"] for s in g]), marker="o", capsize=3,
                    label=label_of(g[0]))


# -- scalability ---------------------------------------------------------------------------


def _scalability_params(quick, sizes, realisations):
    """The runs, and the fixed curvature. At the largest size both readings are one goal:
    its runs are made once, as ``angle``, and copied (:func:`_both_readings`)."""
    sizes = ([5, 6] if quick else [8, 16, 32, 64]) if sizes is None else sorted(set(sizes))
    sheets = ["random", "puckered"] if quick else SHEETS
    realisations = (2 if quick else 8) if realisations is None else realisations
    kappa = ANGLE / cylinder_width(max(sizes))
    params = []
    for p in _grid(sheets, realisations, n=sizes):
        # the bistability survey of the flat sheet at the smallest size only: it costs a
        # relaxation per candidate node
        params.append({**p, "goal": "angle", "angle": ANGLE, "survey": p["n"] == min(sizes)})
        if p["n"] != max(sizes):
            params.append({**p, "goal": "curvature", "angle": kappa * cylinder_width(p["n"])})
    return params, kappa


def _both_readings(rows):
    """The rows, with those of the largest size also as the fixed-curvature reading, in the
    order sheet, goal, n."""
    n_max = max(r["n"] for r in rows)
    rows = rows + [{**r, "goal": "curvature"} for r in rows if r["n"] == n_max]
    sheets = list(SHEETS)
    return sorted(rows, key=lambda r: (sheets.index(r["sheet"]), r["goal"] != "angle", r["n"]))


@figure
def _plot_scalability(plt, summary, kappa):
    fig, axes = plt.subplots(1, 3, figsize=(16, 5.5), layout="constrained")
    for ax, goal, title in ((axes[0], "angle", "fixed angle 3 pi / 2"),
                            (axes[1], "curvature", f"fixed curvature {kappa:.3g} / a")):
        _errorbars(ax, [s for s in summary if s["goal"] == goal], "n", ("sheet",), _label)
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        label_axes(ax, "n (n x n sheet)", "eta: mean +- SE", f"eta vs n, {title}")
    ax = axes[2]
    for sheet in dict.fromkeys(s["sheet"] for s in summary):
        g = sorted((s for s in summary if s["sheet"] == sheet and s["goal"] == "angle"),
                   key=lambda s: s["n"])
        ax.errorbar([s["n"] for s in g], [s["thickness_mean"] for s in g],
                    yerr=np.nan_to_num([s["thickness_se"] for s in g]), marker="o",
                    capsize=3, label=SHEETS[sheet][0])
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    label_axes(ax, "n (n x n sheet)", "rms thickness / sqrt(projected area)",
               "relaxed flat sheets: thickness over width")
    handles, labels = axes[0].get_legend_handles_labels()
    for a in axes:
        a.get_legend().remove()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    return fig


@timed
def scalability(out_dir, *, quick=False, executor=None, callback=None, sizes=None,
                realisations=None, store=None):
    """eta against n for the proposed families, at fixed angle and at fixed curvature.

    ``sizes`` (default 8, 16, 32, 64) and ``realisations`` per group (default 8) override
    the full run's settings; ``store`` (a :class:`springfem.runs.store.Store`) keeps every
    shaping as it finishes and reads back those it holds (:func:`springfem.runs.ensemble.run`).
    """
    params, kappa = _scalability_params(quick, sizes, realisations)
    rows = _both_readings(ensemble.run(proposal_task, params, executor=executor,
                                       callback=callback, store=store))

    def angles(summary):
        for s in summary:
            s["angle"] = next(r["angle"] for r in rows
                              if (r["sheet"], r["goal"], r["n"]) == (s["sheet"], s["goal"], s["n"]))

    return _ensemble_report(
        out_dir, "scalability", "eta vs n for plain, hierarchical and lower-pyramid sheets, "
        "edge springs 0.1, paper bending, gradient flow", rows, ("sheet", "goal", "n"), [
            ("sheet", _label), ("goal", "goal"), ("n", "n"), ("angle (rad)", "angle"),
            ("runs", "count"), ("eta mean (SE)", _cell("eta")),
            ("thickness / width mean (SE)", _cell("thickness")),
            ("apex height / a (SE)", _cell("apex_height")),
            ("bistable fraction (SE)", _cell("bistable_fraction")), ("converged", "converged")],
        lambda path, summary: _plot_scalability(path, summary, kappa), notes=[
            "bistable fraction: of the interior nodes of the relaxed flat sheet "
            "(springfem.protocols.bistability.survey), at the smallest size",
            f"goal 'angle': the 3 pi / 2 cylinder; goal 'curvature': 1 / R = {kappa:.4g} / a "
            "at every n (the angle is that curvature times the sheet's width "
            "(n - 1) sqrt(3) / 2 a)",
            "thickness: the relaxed flat sheet's rms distance from its mid-plane over the "
            "square root of its projected area"], decorate=angles)


# -- weak-curvature ------------------------------------------------------------------------

PYRAMIDS = ("puckered", "pyramids-0.5", "pyramids-0.25")


def _weak_params(quick):
    if quick:
        return _grid(["puckered", "pyramids-0.25"], 2, n=[6], angle=[np.pi / 2, ANGLE])
    return _grid(list(PYRAMIDS), 8, n=[10], angle=[np.pi / 4, np.pi / 2, np.pi, ANGLE])


@figure
def _plot_weak(plt, summary):
    fig, ax = plt.subplots(figsize=(6, 4))
    _errorbars(ax, summary, "angle", ("sheet",), _label)
    ax.set_yscale("log")
    label_axes(ax, "cylinder angle (rad)", "eta: mean +- SE",
               "eta vs imposed curvature, pyramids of three heights")
    ax.legend(fontsize=8)
    return fig


@timed
def weak_curvature(out_dir, *, quick=False, executor=None, callback=None, store=None):
    """eta against the cylinder's angle for pyramids of three heights."""
    rows = ensemble.run(proposal_task, _weak_params(quick), executor=executor, store=store,
                        callback=callback)
    return _ensemble_report(
        out_dir, "weak-curvature", "eta vs cylinder angle, puckered sheets with the default "
        "and lowered pyramids, edge springs 0.1, paper bending, gradient flow", rows,
        ("sheet", "n", "angle"), [
            ("sheet", _label), ("n", "n"), ("angle (rad)", "angle"), ("runs", "count"),
            ("eta mean (SE)", _cell("eta")), ("apex height / a (SE)", _cell("apex_height")),
            ("converged", "converged")], _plot_weak)


# -- compound ------------------------------------------------------------------------------


def _compound_params(quick):
    if quick:
        return (_grid(["puckered"], 1, n=[7], surface=["sphere"], curvature=[0.2],
                      folds=list(FOLD_KINDS))
                + _grid(["puckered"], 1, n=[7], surface=["saddle"], curvature=[0.05],
                        folds=list(FOLD_KINDS)))
    return (_grid(["puckered"], 8, n=[10], surface=["sphere"], curvature=[0.08, 0.16, 0.24],
                  folds=list(FOLD_KINDS))
            + _grid(["puckered"], 8, n=[10], surface=["saddle"], curvature=[0.02, 0.05, 0.1],
                    folds=list(FOLD_KINDS)))


@figure
def _plot_compound(plt, summary):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, surface in zip(axes, ("sphere", "saddle")):
        _errorbars(ax, [s for s in summary if s["surface"] == surface], "curvature",
                   ("folds",), lambda s: {"none": "no fold lines", "hinges": "weak hinges",
                                          "springs": "weak springs"}[s["folds"]])
        ax.set_yscale("log")
        label_axes(ax, "goal curvature (1 / a)", "eta: mean +- SE", f"{surface}")
        ax.legend(fontsize=8)
    return fig


@timed
def compound(out_dir, *, quick=False, executor=None, callback=None, store=None):
    """Sphere caps and saddles of several curvatures, with and without fold lines."""
    rows = ensemble.run(proposal_task, _compound_params(quick), executor=executor, store=store,
                        callback=callback)
    return _ensemble_report(
        out_dir, "compound", "sphere caps and saddles with and without fold lines, puckered "
        "sheets, edge springs 0.1, paper bending, gradient flow", rows,
        ("sheet", "n", "surface", "curvature", "folds"), [
            ("sheet", _label), ("n", "n"), ("surface", "surface"),
            ("curvature (1/a)", "curvature"), ("fold lines", "folds"), ("runs", "count"),
            ("eta mean (SE)", _cell("eta")), ("converged", "converged")], _plot_compound,
        notes=[f"fold lines: hinges (weak hinges) or springs (weak springs) a factor "
               f"{WEAKENING} as stiff along six radial rays from the central node (sphere) or "
               "three full lines through it (saddle)"])
