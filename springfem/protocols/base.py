"""The build step: a resolved scene's lattice, model, constraints, start and relax options.

The protocol modules (:mod:`springfem.protocols`) run a scene from these pieces; most start
with :func:`run_relax`, the scene's own relaxation. Every function takes a resolved
:class:`~springfem.scene.schema.Scene` (a path or a plain dict is resolved first).
"""

from __future__ import annotations

import contextlib
import sys
from dataclasses import dataclass, field

import numpy as np

from springfem import lattices
from springfem.energy import potentials
from springfem.energy.constraints import Constraints
from springfem.energy.model import Model
from springfem.errors import SceneError
from springfem.lattices.validation import ZeroAreaError
from springfem.solvers.methods import METHODS
from springfem.solvers.relaxation import absolute_gtol, relax
from springfem.solvers.result import COUNTS, sum_counts
from springfem.solvers.starts import flat_start, relaxed_flat

__all__ = ["Scene", "resolved", "mesh_lattice", "build", "build_lattice", "builder_lattice",
           "relax_options",
           "bending_options", "constraints", "build_parts", "run_relax", "relax_summary",
           "Outcome", "Counter", "summary_head", "COUNTS", "sum_counts"]


class Scene(dict):
    """A resolved scene: one dict per table (a plain, TOML-able dict).

    :func:`springfem.scene.load_scene` returns it, and the functions that take a scene use
    it as it is. ``mesh`` holds the lattice read from a ``[lattice] file`` (unit stiffness),
    so that the file is read once.
    """

    mesh = None


def resolved(scene):
    """``scene`` itself if it is a resolved :class:`Scene`, else a TypeError saying so."""
    if not isinstance(scene, Scene):
        raise TypeError(f"expected a scene resolved by springfem.scene.load_scene, got "
                        f"{type(scene).__name__}")
    return scene


def mesh_lattice(spec):
    """The lattice of a ``[lattice] file`` (its own stiffnesses); SceneError if unreadable."""
    path = spec["file"]
    try:
        # meshio prints failed format guesses to stdout (keep stdout clean for --json) and
        # calls sys.exit(1) when no reader works
        with contextlib.redirect_stdout(sys.stderr):
            return lattices.from_mesh(path, a=spec.get("a"),
                                      degenerate=spec.get("degenerate", "error"),
                                      merge_points=spec.get("merge_points"))
    except (Exception, SystemExit) as err:  # meshio's ReadError, lattices' ValueError
        raise SceneError("[lattice] file", f"cannot use mesh {path}: {_why(err)}") from None


def _why(err):
    """Why a mesh cannot be used: the lattice's own message, else the error's type too."""
    if isinstance(err, SystemExit):
        return "meshio cannot read it"
    if isinstance(err, ZeroAreaError):
        return (f"{err}; remove it, or set [lattice] degenerate = \"drop\" to drop such "
                "triangles with a warning")
    return str(err) if type(err) is ValueError else f"{type(err).__name__}: {err}"


def build_lattice(scene):
    """The lattice a scene declares, stiffnesses scaled by ``[energy] k``.

    Edge springs are not included: their rest lengths need the relaxed sheet, so
    :func:`build` adds them. A mesh lattice is the one :func:`springfem.scene.load_scene`
    read.
    """
    s = resolved(scene)
    spec, k = s["lattice"], s["energy"]["k"]
    typ = spec["type"]
    if typ == "mesh":
        lat = s.mesh if s.mesh is not None else mesh_lattice(spec)
        if k != 1.0:
            saved = lat.saved_bending
            lat = lattices.Lattice(lat.points, lat.triangles, lat.springs, lat.rest_length,
                                   lat.stiffness * k, lat.spring_kind, lat.point_data, a=lat.a)
            lat.saved_bending = saved
        return lat
    return builder_lattice(spec, k)


def builder_lattice(spec, k=1.0):
    """The finite sheet of a resolved ``[lattice]`` table of a builder type, stiffness ``k``."""
    typ, rows, cols, a = spec["type"], spec["rows"], spec["cols"], spec["a"]
    if typ == "equilateral":
        return lattices.equilateral(rows, cols, a=a, k=k)
    if typ == "random":
        return lattices.random(rows, cols, spread=spec["spread"], seed=spec["seed"], a=a, k=k)
    if typ == "hierarchical":
        return lattices.hierarchical(rows, cols, spec["levels"], spec["ratio"],
                                     spec["amplitudes"], base=spec["base"],
                                     pattern=spec["pattern"], seed=spec["seed"], a=a, k=k)
    return lattices.puckered(rows, cols, a_m=spec["a_m"], a_l=spec["a_l"],
                             rotate=spec["rotate"], a=a, k=k)


def relax_options(scene, callback=None):
    """Keyword arguments of :func:`springfem.relax` for a scene's ``[solver]`` table.

    Every relaxation a scene causes takes these: ``method``, ``gtol``, ``maxiter``, and
    where set ``gtol_abs``, ``backend`` and every option of the method that the table sets
    (:data:`springfem.solvers.methods.METHODS`).

    Examples
    --------
    >>> from springfem.scene import load_scene
    >>> relax_options(load_scene({"solver": {"method": "flow", "maxiter": 50}}))["maxiter"]
    50
    """
    solver = resolved(scene)["solver"]
    opts = {"method": solver["method"], "gtol": solver["gtol"], "maxiter": solver["maxiter"]}
    if solver.get("gtol_abs") is not None:
        opts["gtol_abs"] = solver["gtol_abs"]
    if "backend" in solver:
        opts["backend"] = solver["backend"]
    for option in METHODS[solver["method"]].all_options():
        if solver.get(option.name) is not None:
            opts[option.name] = solver[option.name]
    if callback is not None:
        opts["callback"] = callback
    return opts


def gtol_abs(scene, model):
    """The absolute gradient max-norm (energy / length) every relaxation of a scene stops at.

    ``[solver] gtol_abs`` when set, else ``[solver] gtol`` times the model's force unit k a
    (:func:`springfem.solvers.relaxation.absolute_gtol`): the one place a scene's tolerance
    is made absolute, for what :func:`springfem.relax` is not given (a corrector's
    tolerance, the convergence test of an unrelaxed state, the summary).
    """
    solver = resolved(scene)["solver"]
    return absolute_gtol(model, solver["gtol"], solver.get("gtol_abs"))


def bending_options(scene):
    """``bending``, ``C`` and ``k_theta`` of :class:`~springfem.energy.model.Model` for a scene."""
    energy = resolved(scene)["energy"]
    bending = None if energy["bending"] == "none" else energy["bending"]
    return {"bending": bending, "C": energy.get("C"), "k_theta": energy.get("k_theta")}


def _load_terms(loads, n):
    terms = []
    if loads["forces"]:
        terms.append(potentials.point_forces([f["node"] for f in loads["forces"]],
                                             [f["force"] for f in loads["forces"]]))
    for name in ("radial", "wall"):
        spec = loads[name]
        if spec is None:
            continue
        nodes = np.arange(n) if spec["nodes"] == "all" else spec["nodes"]
        kw = {key: v for key, v in spec.items() if key not in ("strength", "nodes")}
        terms.append(getattr(potentials, name)(nodes, spec["strength"], **kw))
    return terms


def constraints(scene):
    """The :class:`~springfem.energy.constraints.Constraints` of ``[constraints]``, or None."""
    spec = resolved(scene)["constraints"]
    if not any(spec.values()):
        return None
    return Constraints(
        fixed=spec["fixed"],
        lines={r["node"]: r["direction"] for r in spec["lines"]},
        planes={r["node"]: r["normal"] for r in spec["planes"]},
        prescribed={r["node"]: r["position"] for r in spec["prescribed"]},
    )


def build_parts(scene, callback=None):
    """:func:`build`, plus the reference relaxation of a sheet with edge springs.

    Parameters
    ----------
    scene : Scene
    callback : callable, optional
        Passed to the reference relaxation (with ``[energy] edge_springs > 0``).

    Returns
    -------
    tuple
        ``(lattice, model, constraints, x0, reference)``: as :func:`build`, and the
        :class:`~springfem.solvers.result.RelaxResult` of the sheet relaxed without its edge
        springs (None without edge springs).
    """
    s = resolved(scene)
    lat = build_lattice(s)
    e, start = s["energy"], s["start"]
    bend = bending_options(s)
    reference = None
    if e["edge_springs"] > 0:
        # rest lengths of the edge springs from the sheet relaxed without them
        # (free: no constraints, no loads), which is then the start of the scene's run.
        lat, _, reference = relaxed_flat(
            lat, **bend, edge_springs=e["edge_springs"], noise=start["noise"],
            seed=start["seed"], relax_options=relax_options(s, callback))
        x0 = reference.x
    else:
        x0 = flat_start(lat, start["noise"], start["seed"])
    model = Model(lat, bend["bending"], C=bend["C"], k_theta=bend["k_theta"],
                  terms=_load_terms(s["loads"], lat.n_nodes), **_saved_hinges(lat, bend))
    return lat, model, constraints(s), x0, reference


def _saved_hinges(lattice, bend):
    """The rest angles (dihedral) or offset (paper) of a state springfem wrote, when the
    scene's bending is the one it was written with: the scene has no keys for them."""
    saved = lattice.saved_bending or {}
    if bend["bending"] is None or saved.get("bending") != bend["bending"]:
        return {}
    return {kw: saved[kw] for kw in ("theta0", "offset") if kw in saved}


def build(scene):
    """Everything :func:`springfem.relax` needs to run a scene's relaxation.

    Parameters
    ----------
    scene : Scene

    Returns
    -------
    lattice : Lattice
        With edge springs when ``[energy] edge_springs > 0``.
    model : Model
        Springs, the declared bending and the declared loads.
    constraints : Constraints or None
    x0 : ndarray, shape (N, 3)
        The start: the flat sheet plus ``[start]`` noise, or, with edge springs, that sheet
        relaxed without them (this relaxation runs here, with the scene's solver).

    Examples
    --------
    >>> import springfem
    >>> from springfem.scene import load_scene
    >>> scene = load_scene({"lattice": {"type": "random", "rows": 4, "cols": 4}})
    >>> lat, model, cons, x0 = build(scene)
    >>> springfem.relax(model, x0, constraints=cons).converged
    True
    """
    return build_parts(scene)[:4]


def relax_summary(res):
    """The JSON-able numbers of a :class:`~springfem.solvers.result.RelaxResult`: its
    :data:`~springfem.solvers.result.COUNTS` (``nit``, ``nfactor``, ``nsolve``, ``nfev``,
    ``njev``, ``nhev``), and ``nflow`` and ``nreject``, the accepted and rejected steps,
    for the flow."""
    out = {"energy": float(res.energy), "grad_norm": float(res.grad_norm),
           **sum_counts(res), "converged": bool(res.converged),
           "status": int(res.status), "message": str(res.message), "method": str(res.method),
           "backend": None if res.get("backend") is None else str(res.backend)}
    out.update({k: int(res[k]) for k in ("nflow", "nreject") if res.get(k) is not None})
    return out


@dataclass
class Outcome:
    """What a protocol's ``run`` hands back to :func:`~springfem.scene.run.run_scene`.

    ``result`` holds the protocol's JSON-able numbers; ``lattice``, ``model`` and ``x`` the
    final state that ``[output]`` files show (None: the protocol writes no files),
    ``point_data`` extra VTU point arrays, ``series`` a PVD series (``path``, ``frames``,
    optional ``times`` and ``reference``), ``picture`` keyword arguments of
    :func:`springfem.io.snapshot_png` for the ``[output] png`` (e.g. ``goal``, the goal
    surface in the frame of ``x``, and a ``title``),
    ``field_data`` extra VTU field data (numbers and lists of numbers, beside the run
    metadata).
    """

    result: dict
    lattice: object = None
    model: object = None
    x: np.ndarray = None
    point_data: dict = field(default=None)
    series: dict = field(default=None)
    picture: dict = field(default=None)
    field_data: dict = field(default=None)


def run_relax(scene, callback=None):
    """Relax a scene from its start with its ``[solver]`` table.

    Parameters
    ----------
    scene : Scene
    callback : callable, optional
        Passed to every relaxation.

    Returns
    -------
    tuple
        ``(summary, lattice, model, x)``: :func:`relax_summary` of the result (with edge
        springs also ``reference_energy`` and ``reference_converged``, and counts that sum
        the reference relaxations too: every relaxation run here), the lattice and model of
        :func:`build`, the relaxed positions (N, 3).
    """
    s = resolved(scene)
    lat, model, cons, x0, reference = build_parts(s, callback)
    res = relax(model, x0, constraints=cons, **relax_options(s, callback))
    out = relax_summary(res)
    if reference is not None:
        out.update(reference_energy=float(reference.energy),
                   reference_converged=bool(reference.converged), **sum_counts(reference, res))
    return out, lat, model, res.x


class Counter:
    """A relax callback that counts the iterations it sees, passing each call on."""

    def __init__(self, callback):
        self.callback, self.calls = callback, 0

    def __call__(self, res):
        self.calls += 1
        return None if self.callback is None else self.callback(res)


def _describe_lattice(scene, result):
    spec = scene["lattice"]
    size = "" if spec["type"] == "mesh" else f" {spec['rows']} x {spec['cols']}"
    text = (f"{spec['type']}{size}: {result['n_nodes']} nodes, {result['n_springs']} springs, "
            f"{result['n_hinges']} hinges")
    return text + (f" ({spec['file']})" if spec["type"] == "mesh" else "")


def summary_head(scene, result):
    """The first lines of the text summary: the lattice, how the run ended, the energy."""
    how = f"{result['method']}" + (f" ({result['backend']})" if result["backend"] not in
                                   (None, "none") else "")
    state = ("converged" if result["converged"] else f"not converged ({result['message']})")
    return [
        f"lattice   {_describe_lattice(scene, result)}",
        f"{result['protocol']:<9} {how}: {state} after {result['nit']} iterations, "
        f"{result['time_s']:.2f} s",
        f"energy    {result['energy']:.10e} (units of k a^2), gradient max-norm "
        f"{result['grad_norm']:.2e}",
    ]
