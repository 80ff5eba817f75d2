"""``hysteresis`` and ``springback``: memory under displacement control and under a squeeze.

``hysteresis``: the protocol (:func:`springfem.protocols.hysteresis.hysteresis`) on
random 8 x 8 sheets with edge springs and paper bending, an ensemble over lattice seeds,
next to an equilateral control sheet whose flat ground state is unique (no loop).
``springback``: the nearly closed (1.9 pi) 7 x 7 puckered cylinder squeezed and released
(:func:`springfem.protocols.springback.springback`), an ensemble over start seeds.
"""

from __future__ import annotations

import numpy as np

from springfem import io, lattices
from springfem.protocols.hysteresis import hysteresis
from springfem.protocols.shape import shape
from springfem.protocols.springback import CONTACT_RANGE, CONTACT_STIFFNESS, springback
from springfem.reproduce._plot import figure, label_axes
from springfem.reproduce._report import (
    Report,
    Timer,
    convergence_notes,
    markdown_table,
    timed,
    write_outputs,
)
from springfem.runs import ensemble
from springfem.solvers.starts import relaxed_flat

__all__ = ["hysteresis_task", "springback_task", "hysteresis_experiment",
           "springback_experiment"]


def hysteresis_task(params):
    """One hysteresis run (ensemble task).

    Parameters
    ----------
    params : dict
        ``sheet`` (``"random"`` or ``"equilateral"``), ``n``, ``lattice_seed``, ``seed``
        (start noise), ``amplitude``, ``step`` (units of a), ``cycles``.

    Returns
    -------
    dict
        ``loop_area`` (last cycle, a^2), ``loop_area_mean`` (over cycles), ``n_jumps``,
        ``n_plateaus``, ``z_range`` (max - min of Z_avg, a), ``converged``, ``nit``,
        ``time_s``; ``_z_mid``, ``_z_avg`` (M,), ``_lattice``, ``_x_released`` (M, N, 3).
    """
    n = int(params["n"])
    lat = (lattices.random(n, n, seed=int(params["lattice_seed"])) if params["sheet"] == "random"
           else lattices.equilateral(n, n))
    lat, model, flat = relaxed_flat(lat, bending="paper", edge_springs=0.1,
                                    seed=int(params["seed"]), relax_options={"method": "flow"})
    h = hysteresis(model, flat.x, amplitude=params["amplitude"], step=params["step"],
                   cycles=int(params["cycles"]), method="flow")
    return {"loop_area": h["loop_area"], "loop_area_mean": float(np.mean(h["loop_areas"])),
            "n_jumps": h["n_jumps"], "n_plateaus": h["n_plateaus"],
            "z_range": float(np.ptp(h["z_avg"])), "converged": h["converged"], "nit": h["nit"],
            "time_s": h["time_s"], "_z_mid": h["z_mid"], "_z_avg": h["z_avg"], "_lattice": lat,
            "_x_released": h["x_released"]}


def _hysteresis_params(quick):
    if quick:
        return [{"sheet": "random", "n": 4, "lattice_seed": 0, "seed": 0, "amplitude": 1.0,
                 "step": 0.5, "cycles": 1},
                {"sheet": "equilateral", "n": 4, "lattice_seed": 0, "seed": 0,
                 "amplitude": 1.0, "step": 0.5, "cycles": 1}]
    random = ensemble.grid(sheet=["random"], n=[8], lattice_seed=range(3), seed=[0],
                           amplitude=[3.0], step=[0.5], cycles=[2])
    return random + [{"sheet": "equilateral", "n": 8, "lattice_seed": 0, "seed": 0,
                      "amplitude": 3.0, "step": 0.5, "cycles": 1}]


@figure
def _plot_loops(plt, rows):
    fig, axes = plt.subplots(1, len(rows), figsize=(3.6 * len(rows), 3.4), sharey=True,
                             squeeze=False)
    for ax, r in zip(axes[0], rows):
        ax.plot(r["_z_mid"], r["_z_avg"], "-o", ms=2.5, lw=0.8)
        ax.plot(r["_z_mid"][0], r["_z_avg"][0], "rs", ms=5)
        seed = f", lattice seed {r['lattice_seed']}" if r["sheet"] == "random" else ""
        ax.set_title(f"{r['sheet']} {r['n']} x {r['n']}{seed}\nloop area "
                     f"{r['loop_area']:.3g} a^2, {r['n_jumps']} jumps", fontsize=8)
        ax.set_xlabel("Z_mid (imposed, a)")
    axes[0, 0].set_ylabel("Z_avg after release (a)")
    return fig


@timed
def hysteresis_experiment(out_dir, *, quick=False, executor=None, callback=None):
    """Z_avg against Z_mid for random sheets and an equilateral control."""
    rows = ensemble.run(hysteresis_task, _hysteresis_params(quick), executor=executor,
                        callback=callback)
    values = ["loop_area", "loop_area_mean", "n_jumps", "n_plateaus", "z_range"]
    summary = ensemble.summarise(rows, by=["sheet", "n"], values=values)
    curves = [{"sheet": r["sheet"], "lattice_seed": r["lattice_seed"], "record": k,
               "z_mid": float(zm), "z_avg": float(za)}
              for r in rows for k, (zm, za) in enumerate(zip(r["_z_mid"], r["_z_avg"]))]
    files = write_outputs(out_dir, "hysteresis", rows, summary, tables={"loops": curves},
                          plot=lambda path: _plot_loops(path, rows))
    first = rows[0]
    files.append(io.write_series(out_dir / "hysteresis.pvd", first["_lattice"],
                                 iter(first["_x_released"])))
    table = markdown_table(summary, [
        ("sheet", "sheet"), ("n", "n"), ("runs", "count"),
        ("loop area (last cycle) mean", "loop_area_mean"), ("SE", "loop_area_se"),
        ("min", "loop_area_min"), ("max", "loop_area_max"),
        ("jumps mean", "n_jumps_mean"), ("plateaus mean", "n_plateaus_mean"),
        ("Z_avg range mean", "z_range_mean")])
    p = _hysteresis_params(quick)[0]
    notes = [f"amplitude {p['amplitude']} a, step {p['step']} a, {p['cycles']} cycle(s) for the "
             "random sheets (the study steps by 0.25 a over 4 cycles, which costs four times "
             "as much); loop area in a^2; the PVD series holds the released states of the "
             "first random sheet"]
    notes += convergence_notes(rows)
    return Report("hysteresis", "middle node stepped up and down, released after each step, "
                  "corners held (random sheets: lattice seeds; equilateral control), edge "
                  "springs 0.1, paper bending, gradient flow", rows, summary, table, files,
                  notes)


# -- springback ----------------------------------------------------------------------------


def springback_task(params):
    """Shape a puckered sheet onto a nearly closed cylinder, squeeze, release (ensemble task).

    Parameters
    ----------
    params : dict
        ``n``, ``seed`` (start noise), ``angle`` (rad), ``strengths`` (list, units of k).

    Returns
    -------
    dict
        ``eta``, ``max_recovered`` (largest recovered relative deformation),
        ``max_strain_recovered`` (largest strain of any spring among the steps before the
        first irreversible one), ``first_irreversible`` (deformation of the first step that
        did not return, NaN if none), ``residual_strain`` (rms strain between start and end
        after release at that step, NaN if none), ``ipr`` (of its dihedral change, NaN if
        none), ``n_returned``, ``self_intersecting`` (some step's surface passed through
        itself; the contact of :func:`springfem.protocols.springback.springback` is on),
        ``converged``,
        ``time_s``; ``_steps`` (list of dicts), ``_lattice``, ``_x`` (shaped),
        ``_x_released`` (the first irreversible end state or None).
    """
    timer = Timer()
    r = shape(lattices.puckered(int(params["n"]), int(params["n"])), angle=params["angle"],
              edge_springs=0.1, seed=int(params["seed"]))
    sb = springback(r["model"], r["x"], strengths=params["strengths"])
    steps = sb["steps"]
    kept = [k for k, s in enumerate(steps) if not s["returned"]]
    before = steps[:kept[0]] if kept else steps
    first = steps[kept[0]] if kept else None
    return {"eta": r["eta"], "max_recovered": sb["max_recovered"],
            "max_strain_recovered": max((s["max_strain"] for s in before), default=0.0),
            "first_irreversible": first["deformation"] if first else float("nan"),
            "residual_strain": first["residual_strain"] if first else float("nan"),
            "self_intersecting": bool(sb["self_intersecting"]),
            "ipr": float("nan") if sb["ipr"] is None else float(sb["ipr"]),
            "n_returned": sum(s["returned"] for s in steps),
            "converged": bool(r["converged"] and all(s["converged"] for s in steps)),
            "time_s": timer(), "_steps": steps, "_lattice": r["lattice"], "_x": r["x"],
            "_x_released": sb["x_released"]}


def _springback_params(quick):
    if quick:
        return [{"n": 7, "seed": 0, "angle": 1.9 * np.pi, "strengths": [1e-3, 1e-2, 1e-1]}]
    return ensemble.grid(n=[7], seed=range(4), angle=[1.9 * np.pi],
                         strengths=[np.geomspace(1e-4, 1e-1, 10).tolist()])


@figure
def _plot_springback(plt, rows):
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for r in rows:
        d = [s["deformation"] for s in r["_steps"]]
        e = [max(s["residual_strain"], 1e-16) for s in r["_steps"]]
        line = ax.semilogy(d, e, "-", lw=1, label=f"seed {r['seed']}, eta {r['eta']:.3g}")[0]
        ok = [s["returned"] for s in r["_steps"]]
        ax.semilogy(np.compress(ok, d), np.compress(ok, e), "o", color=line.get_color(), ms=4)
        ax.semilogy(np.compress(~np.array(ok), d), np.compress(~np.array(ok), e), "x",
                    color=line.get_color(), ms=6)
    ax.axhline(1e-3, color="k", ls=":", lw=1, label="return threshold")
    label_axes(ax, "deformation reached (relative decrease of mean radius)",
               "residual strain after release",
               "7 x 7 puckered, 1.9 pi cylinder: o returned, x kept", title_size=9)
    return fig


@timed
def springback_experiment(out_dir, *, quick=False, executor=None, callback=None):
    """The nearly closed 7 x 7 puckered cylinder squeezed with growing strength."""
    params = _springback_params(quick)
    rows = ensemble.run(springback_task, params, executor=executor, callback=callback)
    for r in rows:
        del r["strengths"]
    summary = ensemble.summarise(rows, by=["n"], values=["eta", "max_recovered",
                                                         "max_strain_recovered",
                                                         "first_irreversible",
                                                         "residual_strain", "ipr"])
    steps = [{"seed": r["seed"], **s} for r in rows for s in r["_steps"]]
    files = write_outputs(out_dir, "springback", rows, summary, tables={"steps": steps},
                          plot=lambda path: _plot_springback(path, rows))
    first = rows[0]
    files.append(io.write_vtu(out_dir / "vtu" / "shaped.vtu", first["_lattice"], first["_x"]))
    if first["_x_released"] is not None:
        files.append(io.write_vtu(out_dir / "vtu" / "first-irreversible.vtu", first["_lattice"],
                                  first["_x_released"], reference=first["_x"]))
    cols = [("n", "n"), ("runs", "count")]
    for key, head in (("eta", "eta"), ("max_recovered", "max recovered"),
                      ("max_strain_recovered", "max spring strain recovered"),
                      ("first_irreversible", "first irreversible"),
                      ("residual_strain", "its residual strain"), ("ipr", "IPR")):
        cols += [(f"{head} mean", f"{key}_mean"), ("SE", f"{key}_se"),
                 ("min", f"{key}_min"), ("max", f"{key}_max")]
    table = markdown_table(summary, cols, digits=3)
    notes = [f"{len(params[0]['strengths'])} squeeze strengths from "
             f"{params[0]['strengths'][0]:g} to {params[0]['strengths'][-1]:g} k, each from the "
             "shaped state; deformation = relative decrease of the mean radius; returned when "
             "the rms spring-length change after release is below 1e-3; IPR of the dihedral "
             "change at the first irreversible step (of "
             f"{len(first['_lattice'].hinges())} hinges); residual strain = rms relative "
             "spring-length change between the shaped state and the released one at that "
             "step; max spring strain = the largest relative length change of any spring while "
             f"squeezed; contact repulsion on (range {CONTACT_RANGE:g} a, stiffness "
             f"{CONTACT_STIFFNESS:g} k): "
             f"{sum(r['self_intersecting'] for r in rows)} of {len(rows)} runs passed through "
             "themselves"]
    notes += convergence_notes(rows)
    return Report("springback", "7 x 7 puckered sheet (edge springs 0.1, paper bending) on a "
                  "1.9 pi cylinder, squeezed towards its axis and released, gradient flow, "
                  "start seeds", rows, summary, table, files, notes)
