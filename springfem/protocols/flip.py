"""The ``flip`` protocol: relax the sheet, flip one apex (docs/model.md), relax, report changes."""

import numpy as np

from springfem.protocols import eta
from springfem.protocols.base import Outcome, relax_options, run_relax, sum_counts, summary_head
from springfem.protocols.bistability import flip, interior_rings
from springfem.protocols.checks import SceneError, node, positive

NAME = "flip"
KEYS = {"node": None, "flip_tol": 0.05}
METHOD = "flow"  # which minimum is found matters: the flow unless [solver] method says
RENAMED = {"tol": "renamed: the flip threshold is [protocol] flip_tol ([solver] tol is the "
                  "flow's step-error tolerance)"}


def resolve(t):
    """``node`` (None: automatic; checked against the lattice in :func:`check`), ``flip_tol``."""
    return {"node": t.get("node"),
            "flip_tol": positive("[protocol] flip_tol", t.get("flip_tol", KEYS["flip_tol"]))}


def check(scene, n_nodes):
    """The node is a node of the lattice; the protocol sets its own constraints."""
    p = scene["protocol"]
    if p["node"] is not None:
        p["node"] = node("[protocol] node", p["node"], n_nodes)
    if any(scene["constraints"].values()):
        raise SceneError("[constraints]", f"protocol {NAME!r} sets its own constraints")


def flip_node(lat, x, i):
    """``[protocol] node``, or the interior apex (any interior node for a lattice without
    apexes) nearest the middle of the sheet; SceneError for a node that is not interior."""
    interior = interior_rings(lat)[:, 0] >= 0
    if i is not None:
        if not interior[i]:
            raise SceneError("[protocol] node", f"node {i} is not an interior node (six "
                                                "neighbours): only those can be flipped")
        return i
    pick = interior & np.asarray(lat.point_data.get("apex", interior), dtype=bool)
    if not pick.any():
        raise SceneError("[protocol] node", "the sheet has no interior node to flip")
    middle = 0.5 * (x.max(axis=0) + x.min(axis=0))
    cand = np.flatnonzero(pick)
    return int(cand[np.argmin(np.linalg.norm(x[cand, :2] - middle[:2], axis=1))])


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Relax, flip the node, relax: ``node``, ``flipped``, ``node_displacement``, the energies,
    ``rmsd``, ``moved_most`` and their distances, the fitted curvatures and the changes of
    deficit and mean curvature (``nit``, ``nfev`` and the other counts: every relaxation); the VTU
    carries ``flip_displacement``, ``flip_distance`` and ``mean_curvature_change``. Both
    relaxations take the scene's ``[solver]`` table."""
    out, lat, model, x = run_relax(scene, callback)
    p = scene["protocol"]
    i = flip_node(lat, lat.points, p["node"])
    r = flip(model, x, i, flip_tol=p["flip_tol"], n_top=10, callback=callback,
             **relax_options(scene))
    k0, k1 = (eta.quadric_curvatures(y)[0] for y in (x, r["x"]))
    out.update(**sum_counts(out, r["counts"]), node=i, flipped=bool(r["flipped"]),
               node_displacement=r["node_displacement"],
               energy_before=r["energy_before"], energy_after=r["energy_after"],
               rmsd=r["rmsd"], moved_most=[int(j) for j in r["moved_most"]],
               moved_most_distance=[float(r["displacement"][j]) for j in r["moved_most"]],
               fit_curvatures_before=k0.tolist(), fit_curvatures_after=k1.tolist(),
               total_deficit_change=r["total_deficit_change"],
               mean_curvature_change_total=r["mean_curvature_change_total"],
               mean_curvature_change_rms=r["mean_curvature_change_rms"],
               converged=bool(out["converged"] and r["converged"]))
    point_data = {"flip_displacement": r["x"] - x, "flip_distance": r["displacement"],
                  "mean_curvature_change": r["mean_curvature_change"]}
    return Outcome(out, lat, model, r["x"], point_data)


def _pair(v):
    return f"({v[0]:.4g}, {v[1]:.4g})"


def summary(scene, result):
    """The shared lines, then what the flip did."""
    state = "flipped" if result["flipped"] else "did not flip (relaxed back)"
    return [*summary_head(scene, result),
            f"flip      node {result['node']} {state}: energy "
            f"{result['energy_before']:.6e} -> {result['energy_after']:.6e}, fitted "
            f"curvatures {_pair(result['fit_curvatures_before'])} -> "
            f"{_pair(result['fit_curvatures_after'])}; moved most: {result['moved_most'][:5]}"]
