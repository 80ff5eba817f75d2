"""``bistability``: which nodes have a second stable state, in random and puckered sheets.

Random part: flat random 8 x 8 sheets with edge springs and paper bending, 7 lattice seeds;
every interior node surveyed (:func:`springfem.protocols.bistability.survey`, the
0.05 a and 0.3 a / 30-trial rules); the angular deficits of bistable and monostable nodes.
Puckered part: a flat 7 x 7 puckered sheet and the same sheet shaped onto the 3 pi / 2
cylinder, both surveyed: which apexes are bistable and which nodes change status when the
sheet is shaped; and the flip of the apex nearest the centre of the flat sheet, with its
effect on the whole sheet's curvature.
"""

from __future__ import annotations

import numpy as np

from springfem import io, lattices
from springfem.protocols.bistability import flip, survey
from springfem.protocols.shape import shape
from springfem.reproduce._plot import figure, label_axes
from springfem.reproduce._report import Report, Timer, markdown_table, timed, write_outputs
from springfem.runs import ensemble
from springfem.solvers.starts import relaxed_flat

__all__ = ["random_survey_task", "puckered_survey_task", "bistability_experiment"]


def _survey_fields(lat, s):
    d = s["angular_deficit"]
    sur = s["surveyed"]
    bi = s["bistable"]
    return {"n_surveyed": s["n_surveyed"], "n_bistable": s["n_bistable"],
            "fraction": s["n_bistable"] / max(s["n_surveyed"], 1),
            "deficit_bistable": float(np.mean(d[bi])) if bi.any() else float("nan"),
            "deficit_monostable": (float(np.mean(d[sur & ~bi])) if (sur & ~bi).any()
                                   else float("nan")),
            "_surveyed": sur, "_bistable": bi, "_deficit": d, "_other_energy": s["other_energy"]}


def random_survey_task(params):
    """Survey a relaxed flat random sheet (ensemble task).

    Parameters
    ----------
    params : dict
        ``n``, ``lattice_seed``, ``seed`` (start noise).

    Returns
    -------
    dict
        ``n_surveyed``, ``n_bistable``, ``fraction``, mean angular deficit (rad) of bistable
        and of monostable surveyed nodes, ``time_s``; per-node arrays ``_surveyed``,
        ``_bistable``, ``_deficit``, ``_other_energy`` (N,).
    """
    timer = Timer()
    lat = lattices.random(int(params["n"]), int(params["n"]), seed=int(params["lattice_seed"]))
    lat, model, flat = relaxed_flat(lat, bending="paper", edge_springs=0.1,
                                    seed=int(params["seed"]), relax_options={"method": "flow"})
    s = survey(model, flat.x, method="flow")
    return {**_survey_fields(lat, s), "time_s": timer()}


def puckered_survey_task(params):
    """Survey a puckered sheet, flat (``shaped = False``) or shaped onto the cylinder.

    Parameters
    ----------
    params : dict
        ``n``, ``seed``, ``shaped`` (bool), ``flip`` (bool: also flip the apex nearest the
        centre and report the curvature change).

    Returns
    -------
    dict
        As :func:`random_survey_task`, plus ``n_apex``, ``apex_bistable`` (count),
        ``saddle_bistable`` (bistable nodes with negative angular deficit), ``eta`` (NaN
        when flat); with ``flip``: ``flip_node``, ``flipped``, ``flip_energy_change`` (k
        a^2), ``flip_deficit_change`` (rad, total over interior nodes),
        ``flip_curvature_rms`` (rms change of the mean curvature, 1 / a), ``flip_moved``
        (nodes moved more than 0.05 a); ``_lattice``, ``_x``, ``_apex``.
    """
    timer = Timer()
    lat = lattices.puckered(int(params["n"]), int(params["n"]))
    if params["shaped"]:
        r = shape(lat, angle=1.5 * np.pi, edge_springs=0.1, seed=int(params["seed"]))
        lat, model, x, eta = r["lattice"], r["model"], r["x"], r["eta"]
    else:
        lat, model, flat = relaxed_flat(lat, bending="paper", edge_springs=0.1,
                                        seed=int(params["seed"]),
                                        relax_options={"method": "flow"})
        x, eta = flat.x, float("nan")
    s = survey(model, x, method="flow")
    apex = np.asarray(lat.point_data["apex"], dtype=bool)
    out = {**_survey_fields(lat, s), "eta": eta, "n_apex": int(apex.sum()),
           "apex_bistable": int((s["bistable"] & apex).sum()),
           "saddle_bistable": int((s["bistable"] & (s["angular_deficit"] < 0)).sum()),
           "_lattice": lat, "_x": x, "_apex": apex}
    if params.get("flip"):
        idx = np.flatnonzero(apex)
        centre = lat.points[:, :2].mean(axis=0)
        node = int(idx[np.argmin(np.linalg.norm(lat.points[idx, :2] - centre, axis=1))])
        f = flip(model, x, node, method="flow")
        out.update(flip_node=node, flipped=bool(f["flipped"]),
                   flip_energy_change=f["energy_after"] - f["energy_before"],
                   flip_deficit_change=f["total_deficit_change"],
                   flip_curvature_rms=f["mean_curvature_change_rms"],
                   flip_moved=int((f["displacement"] > 0.05 * lat.a).sum()))
    out["time_s"] = timer()
    return out


def _params(quick):
    randoms = ensemble.grid(part=["random"], n=[5 if quick else 8],
                            lattice_seed=range(2 if quick else 7), seed=[0])
    n = 5 if quick else 7
    puck = [{"part": "puckered flat", "n": n, "seed": 0, "shaped": False, "flip": True},
            {"part": "puckered shaped", "n": n, "seed": 0, "shaped": True, "flip": False}]
    return randoms, puck


def _node_rows(rows):
    out = []
    for r in rows:
        for i in np.flatnonzero(r["_surveyed"]):
            out.append({"part": r["part"], "lattice_seed": r.get("lattice_seed", ""),
                        "node": int(i), "angular_deficit": float(r["_deficit"][i]),
                        "bistable": bool(r["_bistable"][i]),
                        "other_energy": float(r["_other_energy"][i])})
    return out


@figure
def _plot(plt, randoms, flat, shaped):
    fig, (ax, bx, cx) = plt.subplots(1, 3, figsize=(13, 4))
    d = np.concatenate([r["_deficit"][r["_surveyed"]] for r in randoms])
    b = np.concatenate([r["_bistable"][r["_surveyed"]] for r in randoms])
    bins = np.linspace(d.min(), d.max(), 25)
    ax.hist([d[b], d[~b]], bins=bins, stacked=True, label=[f"bistable ({b.sum()})",
                                                         f"monostable ({(~b).sum()})"])
    label_axes(ax, "angular deficit (rad)", "interior nodes", f"{len(randoms)} flat random sheets",
               title_size=9)
    for axis, r, title in ((bx, flat, "flat"), (cx, shaped, "shaped (3 pi / 2)")):
        p = r["_lattice"].points
        sur, bi, apex = r["_surveyed"], r["_bistable"], r["_apex"]
        axis.triplot(p[:, 0], p[:, 1], r["_lattice"].triangles, color="0.85", lw=0.5)
        axis.scatter(p[sur & ~bi, 0], p[sur & ~bi, 1], c="tab:blue", s=25, label="monostable")
        axis.scatter(p[bi, 0], p[bi, 1], c="tab:red", s=40, label="bistable")
        axis.scatter(p[apex, 0], p[apex, 1], facecolors="none", edgecolors="k", s=110,
                     label="apex")
        if r is shaped:
            changed = sur & (bi != flat["_bistable"])
            axis.scatter(p[changed, 0], p[changed, 1], marker="x", c="k", s=60,
                         label=f"changed ({changed.sum()})")
        axis.set_aspect("equal")
        axis.set_axis_off()
        n = r["_lattice"].point_data["row"].max() + 1
        axis.set_title(f"{n} x {n} puckered, {title}", fontsize=9)
        axis.legend(fontsize=6, loc="upper right")
    return fig


@timed
def bistability_experiment(out_dir, *, quick=False, executor=None, callback=None):
    """Bistable nodes of flat random sheets and of a flat and a shaped puckered sheet."""
    rp, pp = _params(quick)
    n = pp[0]["n"]
    total = len(rp) + len(pp)

    def prog(offset):
        return None if callback is None else (lambda done, _n: callback(offset + done, total))

    randoms = ensemble.run(random_survey_task, rp, executor=executor, callback=prog(0))
    flat, shaped = ensemble.run(puckered_survey_task, pp, executor=executor,
                                callback=prog(len(rp)))
    changed = flat["_surveyed"] & (flat["_bistable"] != shaped["_bistable"])
    shaped["changed_vs_flat"] = int(changed.sum())
    flat["changed_vs_flat"] = 0
    rows = randoms + [flat, shaped]
    summary = ensemble.summarise(rows, by=["part"], values=["fraction", "n_bistable",
                                                            "deficit_bistable",
                                                            "deficit_monostable"])
    for s, r in zip(summary[-2:], (flat, shaped)):
        s.update({k: r[k] for k in ("n_apex", "apex_bistable", "saddle_bistable",
                                    "changed_vs_flat")})
    files = write_outputs(out_dir, "bistability", rows, summary,
                          tables={"nodes": _node_rows(rows)},
                          plot=lambda path: _plot(path, randoms, flat, shaped))
    for r, name in ((flat, "puckered-flat"), (shaped, "puckered-shaped")):
        files.append(io.write_vtu(out_dir / "vtu" / f"{name}.vtu", r["_lattice"], r["_x"],
                                  point_data={"bistable": r["_bistable"].astype(float),
                                              "angular_deficit": r["_deficit"]}))
    table = markdown_table(summary, [
        ("sheets", "part"), ("runs", "count"), ("bistable fraction mean", "fraction_mean"),
        ("SE", "fraction_se"), ("min", "fraction_min"), ("max", "fraction_max"),
        ("deficit bistable (rad)", "deficit_bistable_mean"),
        ("deficit monostable (rad)", "deficit_monostable_mean"), ("apexes", "n_apex"),
        ("apexes bistable", "apex_bistable"), ("saddles bistable", "saddle_bistable"),
        ("status changed by shaping", "changed_vs_flat")], digits=3)
    notes = [f"flip of apex {flat['flip_node']} of the flat puckered sheet: "
             f"{'flipped' if flat['flipped'] else 'fell back'}, energy change "
             f"{flat['flip_energy_change']:.3g} k a^2, total angular deficit change "
             f"{flat['flip_deficit_change']:.3g} rad, rms mean-curvature change "
             f"{flat['flip_curvature_rms']:.3g} / a, {flat['flip_moved']} nodes moved more "
             "than 0.05 a",
             f"random sheets: {rp[0]['n']} x {rp[0]['n']}, lattice seeds 0..{len(rp) - 1}, "
             "edge springs 0.1, paper bending; saddle = negative angular deficit"]
    return Report("bistability", "bistability survey (mirror through the rim plane, local "
                  "Newton, 0.3 a kicks x 30, whole-sheet flow) of flat random sheets and a "
                  f"flat and a shaped (3 pi / 2) {n} x {n} puckered sheet", rows, summary,
                  table, files, notes)
