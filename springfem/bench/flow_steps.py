"""Flow steps by lagged-factor PCG against direct factorisations: same end points?

For an ensemble of random sheets (``random(n, n, seed)`` with edge springs, paper or
dihedral bending, flat plus 1e-3 a seeded noise), the implicit gradient flow runs twice at
the same ``tol``: with every step system ``(H + I/dt) dx = -g`` factorised
(``steps="direct"``) and solved by PCG with the lagged factor (``steps="pcg"``). Reported
per sheet: the rms distance between the two end points after the best rigid alignment
(Kabsch), and both runs' factorisations, solves and times.

Run: ``springfem bench flow-steps [--side 8] [--seeds 30] [--bending paper dihedral]``
"""

from __future__ import annotations

import time

import numpy as np

import springfem
from springfem.analysis.geometry import kabsch
from springfem.solvers.starts import flat_start


def compare(side, seed, bending, gtol=1e-8):
    """One sheet: (rmsd / a, {steps: (nfactor, nsolve, time_s, converged)})."""
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(side, side, seed=seed))
    model = springfem.Model(lat, bending=bending)
    x0 = flat_start(lat, 1e-3, seed=seed)
    out, xs = {}, {}
    for steps in ("direct", "pcg"):
        t = time.perf_counter()
        res = springfem.relax(model, x0, method="flow", gtol=gtol, steps=steps)
        out[steps] = (res.nfactor, res.nsolve, time.perf_counter() - t, res.converged)
        xs[steps] = res.x
    return kabsch(xs["pcg"], xs["direct"])[2] / lat.a, out


def add_arguments(p):
    """The options of ``springfem bench flow-steps``."""
    p.add_argument("--side", type=int, default=8, help="sheet side (nodes per row)")
    p.add_argument("--seeds", type=int, default=30, help="sheets per bending (seeds 0, 1, ...)")
    p.add_argument("--bending", nargs="+", default=["paper", "dihedral"])


def run(args):
    """Print one row per sheet and a summary per bending; returns 0."""
    print("| bending | seed | rmsd / a | direct nfactor | pcg nfactor | direct nsolve | pcg nsolve "
          "| direct s | pcg s | converged |")
    print("|" + "---|" * 10)
    rms = {}
    for bending in args.bending:
        for seed in range(args.seeds):
            d, o = compare(args.side, seed, bending)
            rms.setdefault(bending, []).append(d)
            print(f"| {bending} | {seed} | {d:.2e} | {o['direct'][0]} | {o['pcg'][0]} | "
                  f"{o['direct'][1]} | {o['pcg'][1]} | {o['direct'][2]:.2f} | {o['pcg'][2]:.2f} "
                  f"| {o['direct'][3] and o['pcg'][3]} |", flush=True)
    for bending, v in rms.items():
        v = np.asarray(v)
        print(f"\n{bending}: {len(v)} sheets, rmsd max {v.max():.2e} a, median "
              f"{np.median(v):.2e} a, {int(np.sum(v < 1e-6))} below 1e-6 a")
    return 0
