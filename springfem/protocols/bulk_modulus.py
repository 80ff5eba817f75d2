"""The ``bulk-modulus`` protocol of a scene: the 2D bulk modulus of a periodic cell.

The computation is :func:`springfem.periodic.run_bulk_modulus_scene`; this module declares
the scene's keys, hands it the resolved scene (its ``[solver]`` ``backend``, ``gtol`` and
``maxiter`` reach every cell relaxation) and prints its summary.
"""

from springfem.periodic import ROUTES
from springfem.scene.build import Outcome
from springfem.scene.checks import SceneError, boolean, choice, integer, number

NAME = "bulk-modulus"
KEYS = {"route": "both", "max_strain": 3e-3, "n_points": 7, "tension_only": True}
PERIODIC = True


def resolve(t):
    """``route``, ``max_strain``, ``n_points``, ``tension_only``."""
    where = "[protocol]"
    tension_only = boolean(f"{where} tension_only", t.get("tension_only", KEYS["tension_only"]))
    return {"route": choice(f"{where} route", t.get("route", KEYS["route"]), ROUTES),
            "max_strain": number(f"{where} max_strain", t.get("max_strain", KEYS["max_strain"]),
                                 lambda x: 0 < x < 0.1, "a strain in (0, 0.1)"),
            # a cubic through the stretched states needs 4 points, a quadratic 3
            "n_points": integer(f"{where} n_points", t.get("n_points", KEYS["n_points"]),
                                3 + tension_only),
            "tension_only": tension_only}


def check(scene, n_nodes):
    """No edges, constraints, loads or output files; the cells relax with Newton, stopping
    at ``[solver] gtol``."""
    if scene["energy"]["edge_springs"] > 0:
        raise SceneError("[energy] edge_springs", "a periodic cell has no edge")
    for name in ("constraints", "loads", "output"):
        if any(v for v in scene[name].values()):
            raise SceneError(f"[{name}]", f"protocol 'bulk-modulus' takes no {name}")
    solver = scene["solver"]
    if solver["method"] != "newton":
        raise SceneError("[solver] method", "protocol 'bulk-modulus' relaxes its cells with "
                                            f"'newton' only, not {solver['method']!r}")
    for key, why in (("gtol_abs", "give gtol (units of k a)"),
                     ("radius", "its cells take the automatic trust radius")):
        if solver.get(key) is not None:
            raise SceneError(f"[solver] {key}", f"not used by protocol 'bulk-modulus': {why}")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """``K_strain``, ``K_pressure`` and the rest of
    :func:`springfem.periodic.run_bulk_modulus_scene`; no files."""
    from springfem import periodic

    return Outcome(periodic.run_bulk_modulus_scene(scene))


def summary(scene, result):
    """The cell, its ground state and the bulk moduli of each route."""
    lat = scene["lattice"]
    cells = " x ".join(str(c) for c in lat["cells"])
    lines = [f"lattice   periodic {lat['type']} cell, {cells} primitive cells: "
             f"{result['n_nodes']} nodes, {result['n_springs']} springs",
             f"ground    energy {result['ground_energy']:.3e}, area per cell "
             f"{result['area_per_cell']:.6g} a^2, {result['time_s']:.2f} s"]
    for route in ("strain", "pressure"):
        K = result[f"K_{route}"]
        if K is not None:
            linear = result[f"K_{route}_linear"]
            lines.append(f"K_{route:<8} {K:.6g} k   (linear response {linear:.6g})")
    return lines

