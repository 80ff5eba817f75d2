"""Prestrained sheets from flat: Newton with and without the multilevel start.

Cases: pyvista meshes springfem did not make, a plane (``Plane(i_size=10, j_size=10,
i_resolution=R, j_resolution=R).triangulate()``), a polar disc (``Disc(inner=0, outer=5,
r_res=R, c_res=9 R)``, coincident points merged) and a spherical cap of radius 8 over a base
of radius 5 (``Sphere(radius=8, theta_resolution=9 R, phi_resolution=R + 1, end_phi=...)``).
Each spring's rest length is its mesh length times ``1 + 0.15 (r / 5)^2``, r the distance
of its midpoint from the axis: rest lengths that grow towards the rim, a non-Euclidean
(saddle-forming) metric. Paper bending (the default constant), flat start plus 1e-2
seeded noise, ``springfem.relax`` with its defaults and ``maxiter = 5000``; run
``newton`` (the default) and ``newton-multilevel`` (``multilevel=True``).

Per run: iterations of the fine sheet and of every coarse level, factorisations in all,
CPU seconds (one process, the BLAS threads of ``SPRINGFEM_BLAS_THREADS``), the end energy
and gradient, the last gradient norms (how it converged), and whether the end is a minimum
(a Cholesky factorisation of ``H + 1e-6 k I``, as ``springfem bench relax`` checks).

Run: ``springfem bench prestrained [--cases plane-70 disc-577 ...] [--runs newton
newton-multilevel] [--jsonl FILE]``
"""

from __future__ import annotations

import json
import os
import time
import warnings

import numpy as np

import springfem
from springfem.bench.relax import factorises
from springfem.errors import ConvergenceWarning
from springfem.lattices.mesh import from_mesh

#: Case name -> (mesh kind, resolution R).
CASES = {"plane-35": ("plane", 35), "plane-70": ("plane", 70), "disc-577": ("disc", 8),
         "disc-5185": ("disc", 24), "cap-577": ("cap", 8), "cap-5185": ("cap", 24)}
RUNS = ("newton", "newton-multilevel")
#: Relative growth of the rest lengths at the rim (r = 5).
GROWTH = 0.15
#: Iteration limit of every run.
MAXITER = 5000


def mesh(kind, res):
    """The pyvista mesh of a case (triangles only)."""
    import pyvista as pv

    if kind == "plane":
        return pv.Plane(i_size=10, j_size=10, i_resolution=res, j_resolution=res).triangulate()
    if kind == "disc":
        return pv.Disc(inner=0, outer=5, r_res=res, c_res=9 * res).triangulate()
    if kind == "cap":
        return pv.Sphere(radius=8, theta_resolution=9 * res, phi_resolution=res + 1,
                         start_phi=0, end_phi=float(np.degrees(np.arcsin(5 / 8)))
                         ).triangulate().clean()
    raise ValueError(f"unknown mesh kind {kind!r}")


def prestrained(kind, res, growth=GROWTH, seed=0):
    """The model and flat-plus-noise start of a case.

    Returns
    -------
    model : springfem.Model
    x0 : ndarray, shape (N, 3)
    """
    m = mesh(kind, res)
    opts = {"merge_points": True, "degenerate": "drop"}
    with warnings.catch_warnings():  # pyvista's float32 points are upcast: expected here
        warnings.simplefilter("ignore")
        plain = from_mesh(m, **opts)
        x, e = plain.points, plain.edges()  # the springs from_mesh makes, in this order
        length = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
        r = np.linalg.norm(0.5 * (x[e[:, 0]] + x[e[:, 1]])[:, :2], axis=1) / 5.0
        lat = from_mesh(m, rest_length=length * (1 + growth * r ** 2), **opts)
    x0 = lat.points + 1e-2 * np.random.default_rng(seed).standard_normal(lat.points.shape)
    return springfem.Model(lat, "paper"), x0


def one(case, run):
    """Relax one case with one run; a dict of measurements."""
    model, x0 = prestrained(*CASES[case])
    t0, c0 = time.perf_counter(), time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # reported as converged=False
        res = springfem.relax(model, x0, maxiter=MAXITER, multilevel=run == "newton-multilevel")
    cpu, wall = time.process_time() - c0, time.perf_counter() - t0
    levels = res.get("levels", [])
    g = res.history["grad_norm"]
    return {"case": case, "run": run, "nodes": model.n_nodes, "nit": int(res.nit),
            "levels": [(lv["nodes"], lv["nit"]) for lv in levels],
            "nit_all": int(res.nit) + sum(lv["nit"] for lv in levels),
            "nfactor": int(res.nfactor) + sum(lv["nfactor"] for lv in levels),
            "cpu_s": cpu, "wall_s": wall, "energy": float(res.energy),
            "grad_norm": float(res.grad_norm), "last_grad": [float(v) for v in g[-4:]],
            "converged": bool(res.converged), "minimum": factorises(model, res.x),
            "load_1min": os.getloadavg()[0]}


def add_arguments(p):
    """The options of ``springfem bench prestrained``."""
    p.add_argument("--cases", nargs="+", choices=sorted(CASES), default=list(CASES),
                   help="cases to run (default: all)")
    p.add_argument("--runs", nargs="+", choices=RUNS, default=list(RUNS),
                   help="runs per case (default: both)")
    p.add_argument("--jsonl", default=None, metavar="FILE",
                   help="append one JSON record per run to this file")


def table(records):
    """The markdown table of records."""
    lines = ["| case | nodes | run | fine it | coarse levels (nodes: it) | factorisations | "
             "CPU s | energy | last gradients | minimum |", "|" + "---|" * 10]
    for r in records:
        levels = ", ".join(f"{n}: {i}" for n, i in r["levels"]) or "-"
        last = " ".join(f"{v:.0e}" for v in r["last_grad"])
        ok = "yes" if r["minimum"] and r["converged"] else (
            "not converged" if not r["converged"] else "no")
        lines.append(f"| {r['case']} | {r['nodes']} | {r['run']} | {r['nit']} | {levels} | "
                     f"{r['nfactor']} | {r['cpu_s']:.1f} | {r['energy']:.10f} | {last} | {ok} |")
    return "\n".join(lines)


def run(args):
    """Run the chosen cases and runs; print the table. Exit 1 if a run did not converge."""
    records = []
    for case in args.cases:
        for name in args.runs:
            rec = one(case, name)
            records.append(rec)
            print(f"{case} {name}: {rec['nit']} fine iterations, {rec['cpu_s']:.1f} s CPU, "
                  f"converged {rec['converged']}", flush=True)
            if args.jsonl is not None:
                with open(args.jsonl, "a") as fh:
                    fh.write(json.dumps(rec) + "\n")
    print(table(records))
    return 0 if all(r["converged"] and r["minimum"] for r in records) else 1
