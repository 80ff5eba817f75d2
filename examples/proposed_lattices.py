"""The proposed lattice families, relaxed and drawn: python examples/proposed_lattices.py [OUT]

First relaxes two 30 x 30 equilateral sheets with one puckered level of ratio 3 and 6 and
prints their rms thickness (the relief grows with the wavelength). Then builds 24 x 24
sheets: a hierarchical sheet (two puckered levels of ratio 3 over a puckered
base), lower pyramids (a quarter of the default excess) beside the default ones, and a
puckered sheet with six radial fold lines of hinges a tenth as stiff. Relaxes each with the
gradient flow from flat plus 1e-3 a noise, prints its rms thickness over its width, and
writes a PNG of each (coloured by height in units of a; the fold-line sheet by whether a node
is on a weak hinge) to OUT (default ``docs/img/lattices``).
"""

import sys
from pathlib import Path

import numpy as np

import springfem
from springfem.analysis.geometry import apex_heights, rms_thickness
from springfem.energy.terms import default_C
from springfem.io.png import snapshot_png
from springfem.lattices import apex_rims, fold_lines, hierarchical, puckered_scaled
from springfem.solvers.starts import flat_start

out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/img/lattices")
n = 24


def relaxed(lattice, **model):
    res = springfem.relax(springfem.Model(lattice, bending="paper", **model),
                          flat_start(lattice, 1e-3, seed=0))
    thickness, ratio = rms_thickness(res.x, lattice.triangles)
    return res, thickness, ratio


sheets = {
    "hierarchical": (hierarchical(n, n, levels=2, ratio=3), {}),
    "pyramids-default": (puckered_scaled(n, n, 1.0), {}),
    "pyramids-lower": (puckered_scaled(n, n, 0.25), {}),
}
folded = puckered_scaled(n, n, 1.0)
folds = fold_lines(folded, "radial")
sheets["fold-lines"] = (folded, {"C": default_C(1.0, 1.0) * folds.hinge_factor(0.1)})

for b in (3, 6):  # one puckered level over an equilateral base: relief grows with lambda
    lat = hierarchical(30, 30, levels=1, ratio=b, base="equilateral")
    _, thickness, ratio = relaxed(lat)
    print(f"one level, ratio {b}  rms thickness {thickness:.3f} a, over width {ratio:.4f}")

for name, (lat, model) in sheets.items():
    res, thickness, ratio = relaxed(lat, **model)
    line = f"{name:18s} rms thickness {thickness:.3f} a, over width {ratio:.4f}"
    if name.startswith("pyramids"):
        c, rims = apex_rims(lat)
        line += f", mean |apex height| {np.abs(apex_heights(res.x, c, rims)).mean():.3f} a"
    print(line, "" if res.converged else "(not converged)")
    if name == "fold-lines":  # the nodes on the lines' weak hinges, in yellow
        on_line = np.zeros(lat.n_nodes)
        on_line[lat.hinges()[folds.hinges][:, 1:3].ravel()] = 1.0
        snapshot_png(out / f"{name}.png", lat, res.x, scalars=on_line,
                     title="fold lines: nodes of weak hinges (1)", window_size=(800, 600))
    else:
        snapshot_png(out / f"{name}.png", lat, res.x, title=f"{name}: height / a",
                     window_size=(800, 600))
