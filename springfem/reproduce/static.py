"""``floppy`` and ``bulk-modulus``: linear analysis, no dependence on which minimum is found.

``floppy``: the floppiness map of a free 7 x 7 puckered sheet (springs only, relaxed by
Newton to round-off): every coordinate's projection onto the floppy subspace and onto the
whole null space (:func:`springfem.analysis.modes.floppy_modes`), summarised per node class and per
corner (:func:`springfem.analysis.modes.floppiness_by_class`), drawn as one box per node, and the
Maxwell-Calladine count. ``bulk-modulus``: the periodic cells of :mod:`springfem.analysis.periodic`,
both routes (:func:`springfem.protocols.bulk_modulus.bulk_modulus`).
"""

from __future__ import annotations

import numpy as np

from springfem import io, lattices
from springfem.analysis import periodic
from springfem.analysis.modes import floppiness_by_class, floppy_modes, self_stress_count
from springfem.analysis.perimeter import NODE_CLASSES, node_classes
from springfem.energy.model import Model
from springfem.protocols.bulk_modulus import bulk_modulus
from springfem.reproduce._plot import figure, label_axes
from springfem.reproduce._report import Report, Timer, markdown_table, timed, write_outputs
from springfem.runs import ensemble
from springfem.solvers.relaxation import relax
from springfem.solvers.starts import flat_start

__all__ = ["floppy_experiment", "bulk_task", "bulk_modulus_experiment", "CELLS"]


@figure
def _plot_floppiness(plt, lat, F):
    from matplotlib.patches import Rectangle

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    p = lat.points
    cmap = plt.get_cmap("magma")
    for c, ax in enumerate(axes):
        ax.triplot(p[:, 0], p[:, 1], lat.triangles, color="0.8", lw=0.5)
        for i in range(lat.n_nodes):  # a figure, not a hot path: one box per node
            ax.add_patch(Rectangle((p[i, 0] - 0.4, p[i, 1] - 0.4), 0.8, 0.8,
                                   color=cmap(F[i, c]), ec="k", lw=0.3))
        ax.set_xlim(p[:, 0].min() - 0.6, p[:, 0].max() + 0.6)
        ax.set_ylim(p[:, 1].min() - 0.6, p[:, 1].max() + 0.6)
        ax.set_aspect("equal")
        ax.set_axis_off()
        ax.set_title(f"floppiness of {'xyz'[c]} displacements", fontsize=9)
    sm = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0, 1))
    fig.colorbar(sm, ax=axes, shrink=0.8, label="F_i")
    return fig


READINGS = (("remove", "floppy subspace (rigid motions removed)"),
            ("include", "null space (rigid motions included)"))


def _reading_summary(lat, r, rigid, head):
    """One summary row: mean F_z per node class and F_z of each corner, in one reading."""
    F = r.reading(rigid)
    s = floppiness_by_class(F, lat)
    row = {"reading": READINGS[[k for k, _ in READINGS].index(rigid)][1], **head}
    for name, c in s["classes"].items():
        row[f"F_z_{name}"] = None if c["F"] is None else c["F"][2]
        row[f"nodes_{name}"] = c["nodes"]
    for c in s["corners"]:
        row[f"F_z_corner_{c['col']}_{c['row']}"] = c["F"][2]
    row["F_inplane_max"] = float(F[:, :2].max())
    return row, s["corners"]


@timed
def floppy_experiment(out_dir, *, quick=False, executor=None, callback=None):
    """Floppiness of a free 7 x 7 (quick: 5 x 5) puckered sheet, springs only, by node class
    and corner, onto the floppy subspace and onto the whole null space."""
    n = 5 if quick else 7
    lat = lattices.puckered(n, n)
    model = Model(lat)
    res = relax(model, flat_start(lat, 1e-3, 0), method="newton", gtol=1e-12)
    r = floppy_modes(model, res.x, rel_tol=1e-8)
    n_ss = self_stress_count(lat, res.x, rel_tol=1e-8)
    F, F_null = r.floppiness, r.floppiness_null
    cls = node_classes(lat)
    rows = [{"node": i, "row": int(lat.point_data["row"][i]), "col": int(lat.point_data["col"][i]),
             "class": NODE_CLASSES[cls[i]], "F_x": F[i, 0], "F_y": F[i, 1], "F_z": F[i, 2],
             "F_x_null": F_null[i, 0], "F_y_null": F_null[i, 1], "F_z_null": F_null[i, 2]}
            for i in range(lat.n_nodes)]
    head = {"n": n, "nodes": lat.n_nodes, "springs": lat.n_springs, "n_zero": r.n_zero,
            "n_rigid": r.n_rigid, "n_floppy": r.n_floppy, "n_negative": r.n_negative,
            "maxwell": 3 * lat.n_nodes - lat.n_springs - 6 + n_ss, "self_stress": n_ss,
            "gap": r.gap, "converged": bool(res.converged)}
    summary, corners = [], []
    for rigid, _ in READINGS:
        row, corners = _reading_summary(lat, r, rigid, head)
        summary.append(row)
    files = write_outputs(out_dir, "floppy", rows, summary,
                          plot=lambda path: _plot_floppiness(path, lat, F))
    files.append(io.write_vtu(out_dir / "vtu" / "floppy.vtu", lat, res.x,
                              point_data={"floppiness": F, "floppiness_floppy": F,
                                          "floppiness_null": F_null}))
    corner_cols = [(f"F_z {c['class'].split('_')[0]} corner ({c['col']}, {c['row']})",
                    f"F_z_corner_{c['col']}_{c['row']}") for c in corners]
    table = markdown_table(summary, [
        ("reading", "reading"), ("zero modes", "n_zero"), ("rigid", "n_rigid"),
        ("floppy", "n_floppy"), ("3N - S - 6 + self-stress", "maxwell"), ("gap", "gap"),
        ("mean F_z acute corners", "F_z_acute_corner"),
        ("mean F_z obtuse corners", "F_z_obtuse_corner"),
        ("mean F_z other boundary", "F_z_boundary"), ("mean F_z interior", "F_z_interior"),
        *corner_cols, ("max in-plane F", "F_inplane_max")], digits=3)
    counts = {name: summary[0][f"nodes_{name}"] for name in NODE_CLASSES}
    notes = [f"puckered {n} x {n} sheet ({lat.n_nodes} nodes, {lat.n_springs} springs), springs "
             "only, relaxed by Newton to gradient max-norm 1e-12 from flat plus 1e-3 a noise "
             "(seed 0); zero eigenvalue: |lambda| <= 1e-8 lambda_max",
             "node classes (springfem.analysis.perimeter): {acute_corner} acute corners "
             "(2 neighbours), {obtuse_corner} obtuse corners (3 neighbours), {boundary} other "
             "boundary nodes (the zig-zag side nodes with 3 neighbours among them), {interior} "
             "interior nodes".format(**counts)]
    return Report("floppy", f"floppy modes of a free {n} x {n} puckered sheet", rows, summary,
                  table, files, notes)


# -- bulk modulus --------------------------------------------------------------------------

#: Cell name -> (builder arguments of periodic.puckered_cell or None for equilateral,
#: largest strain, exact K or None). Stretched by 0 to +0.3 %, as the reference study does.
CELLS = {
    "equilateral": (None, 3e-3, np.sqrt(3) / 2),
    "symmetric puckered (a_m = a_l = 1.1)": ({"a_m": 1.1, "a_l": 1.1, "rotate": False}, 3e-3,
                                             np.sqrt(3) / 6),
    "unrotated puckered 1.05 / 1.15": ({"a_m": 1.05, "a_l": 1.15, "rotate": False}, 3e-3, None),
    "rotated puckered 1.05 / 1.15": ({"a_m": 1.05, "a_l": 1.15, "rotate": True}, 3e-3, None),
}


def bulk_task(params):
    """Bulk modulus of one periodic cell by both routes (ensemble task).

    Parameters
    ----------
    params : dict
        ``cell`` (a key of :data:`CELLS`), ``cells`` (primitive cells per side), ``seed``.

    Returns
    -------
    dict
        ``K_strain``, ``K_pressure``, their linear-response values (units of k), ``exact``
        (NaN if unknown), ``area_per_cell`` (a^2), ``fit_residual``, ``max_strain_used`` (the
        stretch range of the fits, after any halving), ``converged``, ``n_nodes``, ``time_s``;
        ``_areas``, ``_energies`` (strain route points).
    """
    timer = Timer()
    spec, max_strain, exact = CELLS[params["cell"]]
    cells = (int(params["cells"]), int(params["cells"]))
    cell = (periodic.equilateral_cell(cells) if spec is None
            else periodic.puckered_cell(cells, **spec))
    r = bulk_modulus(cell, route="both", max_strain=max_strain, seed=int(params["seed"]))
    return {"K_strain": r["K_strain"], "K_pressure": r["K_pressure"],
            "K_strain_linear": float(r["K_strain_linear"]),
            "K_pressure_linear": float(r["K_pressure_linear"]),
            "exact": float("nan") if exact is None else float(exact),
            "area_per_cell": r["area_per_cell"], "fit_residual": r["fit_residual"],
            "max_strain_used": r["max_strain_used"], "converged": r["converged"],
            "n_nodes": r["n_nodes"], "time_s": timer(),
            "_areas": np.array(r["strain_areas"]) / r["area"] - 1.0,
            "_energies": np.array(r["strain_energies"]) - r["ground_energy"]}


@figure
def _plot_bulk(plt, rows):
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in rows:
        ax.plot(r["_areas"], r["_energies"] / r["n_nodes"], "o-", ms=3,
                label=f"{r['cell']}: K = {r['K_strain']:.4g}")
    label_axes(ax, "relative area change (A - A0) / A0", "energy change per node (k a^2)",
               "strain route: E(A) of the periodic cells", title_size=9, legend_size=6)
    return fig


@timed
def bulk_modulus_experiment(out_dir, *, quick=False, executor=None, callback=None):
    """K of the four periodic cells, by uniform strain and by pressure."""
    params = ensemble.grid(cell=list(CELLS), cells=[1 if quick else 2], seed=[0])
    rows = ensemble.run(bulk_task, params, executor=executor, callback=callback)
    for r in rows:
        r["strain_vs_pressure"] = r["K_strain"] / r["K_pressure"] - 1.0
        r["strain_vs_exact"] = r["K_strain"] / r["exact"] - 1.0
    files = write_outputs(out_dir, "bulk-modulus", rows, plot=lambda path: _plot_bulk(path, rows))
    table = markdown_table(rows, [
        ("cell", "cell"), ("nodes", "n_nodes"), ("K_strain", "K_strain"),
        ("K_pressure", "K_pressure"), ("exact", "exact"),
        ("K_strain / exact - 1", "strain_vs_exact"),
        ("K_strain / K_pressure - 1", "strain_vs_pressure"),
        ("K_strain linear", "K_strain_linear"), ("K_pressure linear", "K_pressure_linear"),
        ("max strain used", "max_strain_used")], digits=6)
    notes = [f"{params[0]['cells']} x {params[0]['cells']} primitive cells, k = a = 1, springs "
             "only, stretched by 0 to +0.3 % (the range halved where a fit is not smooth: "
             "'max strain used'); the rotated cell is orthotropic, so its two routes measure "
             "different moduli (each matches its own linear response)"]
    return Report("bulk-modulus", "2-D bulk modulus K = A d^2E/dA^2 (strain) and -A dP/dA "
                  "(pressure) of periodic cells", rows, rows, table, files, notes)
