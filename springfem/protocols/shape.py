"""Shaping: relax flat, place on a goal surface, relax, and measure the error eta.

As in docs/model.md: relax a sheet from flat plus a tiny seeded out-of-plane noise; fit its
mid-plane and measure its projected area per node A_r; place the nodes of the regular
lattice, scaled to the same area per node, on the goal surface; relax; compare the shaped and
the flat relaxed sheet with the goal.

Goal surfaces (``surface``), all opening towards +z with the middle of the sheet's bounding
box at the goal's symmetry point:

- ``"cylinder"`` (the study's goal), subtending ``angle``: the lattice is wrapped isometrically
  around the x axis (:func:`springfem.protocols.goals.wrap_on_cylinder`). eta exactly as
  docs/model.md defines it (:func:`springfem.protocols.eta.eta`): each row of nodes is
  averaged into one (y, z) point (the cylinder is invariant along x), each profile is aligned
  to the goal arc by the best 2D rotation + translation, and ``eta = sum Z_i^2 / sum Z0_i^2``
  with ``Z_i`` the distance of row point i to the nearest point of the arc (its ends included). The
  reference study's wording is offered too (``eta_distance="corresponding"``: the distance to
  the point where the row was placed when wrapped; ``eta_fit="sum"``: the alignment minimises
  ``sum Z_i``), for the cylinder only.
- ``"sphere"`` of ``curvature`` 1 / R and ``"saddle"`` z = c (x^2 - y^2) of ``curvature`` c
  (principal curvatures +-2c, Gaussian curvature -4c^2 at the saddle point). No isometric
  placement exists; both use the *geodesic polar map* about the middle of the sheet
  (:func:`springfem.protocols.goals.wrap_on_sphere`,
  :func:`springfem.protocols.goals.wrap_on_saddle`):
  every node keeps its distance from the middle, measured along the geodesic that leaves the
  symmetry point in the node's direction (on the sphere: the azimuthal equidistant map).
  Lengths across those rays shrink on the sphere by ``sin(r/R) / (r/R)`` and grow on the
  saddle; the sheet's area per node is matched in the flat lattice that is mapped, as for the
  cylinder. The goal is bounded like the cylinder's arc: on the sphere the cap about the
  lowest point whose angular radius is the largest polar angle of the placed nodes; on the
  saddle the part above the bounding rectangle (in x, y) of the placed nodes. (An unbounded
  saddle is almost flat far from the saddle point, and a flat sheet slid out there would fit
  it nearly perfectly: eta would lose its meaning.) A sphere cap beyond a hemisphere is
  rejected (the map would fold the sheet over itself); any saddle coefficient c > 0 fits.
  eta generalises the cylinder's (:func:`springfem.protocols.eta.surface_eta`): with no
  translation symmetry to average over, every node is a point; each sheet is aligned to the
  goal by the best 3D rigid motion (least squares of the nearest-point distances, starts from
  the Kabsch fit onto the placed nodes and that fit turned over), and
  ``eta = sum Z_i^2 / sum Z0_i^2`` over the nodes, ``Z_i`` each node's distance to the
  nearest point of the goal. 0: the sheet kept the goal; 1: it is the relaxed flat sheet.

When edge springs are asked for, their rest lengths are the lengths in the sheet relaxed
without them (docs/model.md): that relaxed sheet is then also the relaxed flat sheet
of the full model, since the edge springs add no force there.
"""

from __future__ import annotations

import functools
import time

import numpy as np

from springfem.analysis import geometry
from springfem.analysis.intersection import self_intersects
from springfem.protocols import eta, goals
from springfem.protocols.base import (
    Outcome,
    bending_options,
    build_lattice,
    relax_options,
    relax_summary,
    sum_counts,
    summary_head,
)
from springfem.protocols.checks import SceneError, choice, number, positive, show
from springfem.solvers.relaxation import relax
from springfem.solvers.starts import relaxed_flat

__all__ = ["SURFACES", "GoalError", "wrapped_start", "goal_start", "check_eta_options", "goal_eta",
           "shape"]

#: Goal surfaces of :func:`shape`.
SURFACES = ("cylinder", "sphere", "saddle")


class GoalError(ValueError):
    """A goal-surface parameter that does not fit the sheet; ``parameter`` names it."""

    def __init__(self, parameter, message):
        self.parameter = parameter
        super().__init__(f"{parameter}: {message}")


def _scaled_flat(lattice, x_flat):
    """The flat lattice's (x, y), scaled to the relaxed sheet's projected area per node."""
    A_r = geometry.area_per_node(x_flat, lattice.triangles)
    A_0 = geometry.area_per_node(lattice.points, lattice.triangles, normal=np.array([0, 0, 1.0]))
    return np.sqrt(A_r / A_0) * lattice.points[:, :2]


def wrapped_start(lattice, x_flat, angle):
    """Regular lattice with the relaxed sheet's projected area per node, wrapped on a cylinder.

    Parameters
    ----------
    lattice : Lattice
        Its ``points`` are the regular flat reference (z = 0).
    x_flat : ndarray, shape (N, 3)
        The relaxed flat sheet, whose mid-plane projected area per node is matched.
    angle : float
        Angle subtended by the cylinder (rad), in (0, 2 pi].

    Returns
    -------
    x : ndarray, shape (N, 3)
    R : float
        Radius of the goal cylinder (units of length).
    """
    if not 0 < angle <= 2 * np.pi:
        raise ValueError(f"angle must lie in (0, 2 pi], got {angle!r}")
    return goals.wrap_on_cylinder(_scaled_flat(lattice, x_flat), angle)


def _check_goal(surface, angle, curvature):
    """(angle, curvature) with the defaults filled in; GoalError for a misfit."""
    if surface not in SURFACES:
        raise GoalError("surface", f"expected one of {', '.join(map(repr, SURFACES))}, "
                                   f"got {surface!r}")
    if surface == "cylinder":
        if curvature is not None:
            raise GoalError("curvature", "the cylinder is set by angle (its radius follows from "
                                         "the sheet's width), not by curvature")
        angle = 1.5 * np.pi if angle is None else angle
        if not 0 < angle <= 2 * np.pi:
            raise GoalError("angle", f"must lie in (0, 2 pi], got {angle!r}")
        return float(angle), None
    if angle is not None:
        raise GoalError("angle", f"applies only to the cylinder, not to the {surface}")
    if curvature is None:
        raise GoalError("curvature", f"the {surface} needs a curvature "
                                     "(sphere: 1 / R; saddle: c in z = c (x^2 - y^2))")
    if not (np.isfinite(curvature) and curvature > 0):
        raise GoalError("curvature", f"must be finite and positive, got {curvature!r}")
    return None, float(curvature)


def check_eta_options(surface, distance, fit):
    """GoalError (naming ``eta`` or ``fit``) for an unknown reading of eta, or one that the
    surface does not offer: only the cylinder's row profile has the ``"corresponding"``
    distance and the ``"sum"`` fit."""
    for key, value, choices, default in (("eta", distance, eta.ETA_DISTANCES, "nearest"),
                                         ("fit", fit, eta.ETA_FITS, "least-squares")):
        if value not in choices:
            raise GoalError(key, f"expected one of {', '.join(map(repr, choices))}, "
                                 f"got {value!r}")
        if surface != "cylinder" and value != default:
            raise GoalError(key, f"{value!r} is implemented for the cylinder only; the {surface} "
                                 f"takes {default!r}")


def goal_start(lattice, x_flat, surface="cylinder", *, angle=None, curvature=None):
    """Regular lattice with the relaxed sheet's projected area per node, placed on the goal.

    Parameters
    ----------
    lattice, x_flat
        As :func:`wrapped_start` takes them.
    surface : {"cylinder", "sphere", "saddle"}
    angle : float, optional
        Cylinder only: angle subtended (rad), in (0, 2 pi]; default 3 pi / 2.
    curvature : float, optional
        Sphere (1 / R) and saddle (c in z = c (x^2 - y^2)) only, units of 1 / length, > 0.

    Returns
    -------
    x : ndarray, shape (N, 3)
        The placed nodes (module docstring: isometric wrap or geodesic polar map).
    goal : dict
        ``surface``, ``angle`` (cylinder, else None), ``curvature`` (1 / R for the cylinder),
        ``R`` (cylinder and sphere radius; None for the saddle), and the goal's bound:
        ``theta_max`` (sphere cap's angular radius, rad) or ``half_widths`` (saddle, (2,)).

    Raises
    ------
    GoalError
        (a ``ValueError``) naming ``surface``, ``angle`` or ``curvature`` when it is missing,
        not allowed for the surface, or does not fit (a sphere cap beyond a hemisphere).
    """
    angle, curvature = _check_goal(surface, angle, curvature)
    if surface == "cylinder":
        x, R = wrapped_start(lattice, x_flat, angle)
        return x, {"surface": surface, "angle": angle, "curvature": 1.0 / R, "R": R}
    flat = _scaled_flat(lattice, x_flat)
    goal = {"surface": surface, "angle": None, "curvature": curvature}
    if surface == "sphere":
        try:
            x, theta_max = goals.wrap_on_sphere(flat, 1.0 / curvature)
        except ValueError as err:
            raise GoalError("curvature", f"{curvature!r} does not fit: {err}") from None
        return x, {**goal, "R": 1.0 / curvature, "theta_max": theta_max}
    x, half_widths = goals.wrap_on_saddle(flat, curvature)
    return x, {**goal, "R": None, "half_widths": half_widths}


def goal_eta(x_shaped, x_flat, rows, goal, x_goal, *, distance="nearest", fit="least-squares"):
    """eta of a shaped sheet on the goal of :func:`goal_start` (see the module docstring).

    Parameters
    ----------
    x_shaped, x_flat : ndarray, shape (N, 3)
        Relaxed shaped and relaxed flat sheets.
    rows : ndarray of int, shape (N,)
        Row index of each node (used for the cylinder only).
    goal : dict
        From :func:`goal_start`.
    x_goal : ndarray, shape (N, 3)
        The placed start (starts of the 3D alignments; not used for the cylinder).
    distance : {"nearest", "corresponding"}
        Cylinder only (the sphere and saddle take ``"nearest"``): see
        :func:`springfem.protocols.eta.eta`.
    fit : {"least-squares", "sum"}
        Cylinder only (the sphere and saddle take ``"least-squares"``).

    Returns
    -------
    dict
        ``eta``, ``Z``, ``Z0``: per row for the cylinder (:func:`springfem.protocols.eta.eta`),
        per node for the sphere and the saddle (:func:`springfem.protocols.eta.surface_eta`).

    Raises
    ------
    GoalError
        ``eta`` or ``fit`` other than the default on a sphere or saddle.
    """
    check_eta_options(goal["surface"], distance, fit)
    if goal["surface"] == "cylinder":
        return eta.eta(x_shaped, x_flat, rows, goal["R"], goal["angle"], distance=distance,
                            fit=fit)
    if goal["surface"] == "sphere":
        foot = functools.partial(goals.sphere_cap_foot, R=goal["R"],
                                 theta_max=goal["theta_max"])
    else:
        foot = functools.partial(goals.saddle_foot, c=goal["curvature"],
                                 half_widths=goal["half_widths"])
    return eta.surface_eta(x_shaped, x_flat, foot, x_goal)


def shape(lattice, *, angle=None, surface="cylinder", curvature=None, bending="paper", C=None,
          k_theta=None, edge_springs=0.0, noise=1e-3, seed=0, method="flow",
          eta_distance="nearest", eta_fit="least-squares", **relax_options):
    """Run the shaping protocol on a goal surface and return eta with the relaxed states.

    Parameters
    ----------
    lattice : Lattice
        A builder lattice (its point data must hold the ``row`` index of each node).
    angle : float, optional
        Cylinder only: angle subtended by the goal cylinder (rad); default 3 pi / 2.
    surface : {"cylinder", "sphere", "saddle"}
        The goal (module docstring).
    curvature : float, optional
        Sphere and saddle only (required there): 1 / R of the sphere, c of the saddle
        z = c (x^2 - y^2) (units of 1 / length).
    bending : {None, "paper", "dihedral"}
    C : float, optional
        Paper-hinge constant (default k a^2 / 3000).
    k_theta : float, optional
        Dihedral-hinge stiffness (default 1e-3 k a^2).
    edge_springs : float
        Stiffness ratio of the extra edge springs (0: none).
    noise, seed : float, int
        Out-of-plane noise (units of a) and seed of the flat start.
    method : str
        Minimiser for both relaxations (default the physical gradient flow).
    eta_distance, eta_fit : str
        The reading of eta (:func:`springfem.protocols.eta.eta`): ``"nearest"`` or
        ``"corresponding"``, ``"least-squares"`` or ``"sum"``; the non-defaults for the
        cylinder only.
    **relax_options
        Passed to :func:`springfem.relax` (backend, gtol, maxiter, ...).

    Returns
    -------
    dict
        ``eta``, ``eta_distance``, ``eta_fit``, ``energy`` (shaped), ``energy_flat``, ``nit``
        (both relaxations), ``counts`` (:func:`springfem.protocols.base.sum_counts` of every
        relaxation: the flat one, with its edge-spring reference, and the shaped one),
        ``converged``, ``surface``, ``angle`` (None unless cylinder), ``curvature`` (1 / R for
        the cylinder), ``R`` (cylinder or sphere radius, None for the saddle), ``goal`` (see
        :func:`goal_start`), ``lattice`` (with edge springs), ``model``, ``x_flat``,
        ``x_start``, ``x`` (shaped relaxed), ``flat`` and ``shaped`` (RelaxResults), ``Z``,
        ``Z0`` (per row for the cylinder, per node otherwise), ``fit_curvatures`` (dict
        ``flat``, ``goal``, ``shaped`` -> the principal curvatures (2,) of
        :func:`springfem.protocols.eta.quadric_curvatures` of the relaxed flat sheet, the placed
        start and the relaxed shaped sheet: where eta says how far, these say which way),
        ``self_intersecting`` (the shaped sheet passes through itself,
        :func:`springfem.analysis.intersection.self_intersects`), ``time_s``.

    Raises
    ------
    GoalError
        (a ``ValueError``) for a missing, misplaced or unfitting ``angle`` or ``curvature``,
        or a reading of eta the surface does not offer (``eta``, ``fit``).
    """
    if "row" not in lattice.point_data:
        raise ValueError("shape needs a lattice with 'row' point data (a builder lattice)")
    _check_goal(surface, angle, curvature)  # fail before the relaxation where possible
    check_eta_options(surface, eta_distance, eta_fit)
    t0 = time.perf_counter()
    opts = dict(relax_options, method=method)
    lattice, model, flat = relaxed_flat(lattice, bending=bending, C=C, k_theta=k_theta,
                                        edge_springs=edge_springs, noise=noise, seed=seed,
                                        relax_options=opts)
    x_start, goal = goal_start(lattice, flat.x, surface, angle=angle, curvature=curvature)
    shaped = relax(model, x_start, **opts)
    rows = np.asarray(lattice.point_data["row"])
    m = goal_eta(shaped.x, flat.x, rows, goal, x_start, distance=eta_distance, fit=eta_fit)
    return {
        "eta": float(m["eta"]), "eta_distance": eta_distance, "eta_fit": eta_fit,
        "energy": shaped.energy, "energy_flat": flat.energy,
        "nit": int(flat.nit + shaped.nit), "counts": sum_counts(flat, shaped),
        "converged": bool(flat.converged and shaped.converged),
        "grad_norm": shaped.grad_norm, "surface": surface, "angle": goal["angle"],
        "curvature": float(goal["curvature"]),
        "R": None if goal["R"] is None else float(goal["R"]), "goal": goal, "lattice": lattice,
        "model": model, "x_flat": flat.x, "x_start": x_start, "x": shaped.x, "flat": flat,
        "shaped": shaped, "Z": m["Z"], "Z0": m["Z0"],
        "profile": m.get("profile"), "profile0": m.get("profile0"),
        "self_intersecting": self_intersects(shaped.x, lattice.triangles),
        "fit_curvatures": {name: eta.quadric_curvatures(x)[0] for name, x in
                           (("flat", flat.x), ("goal", x_start), ("shaped", shaped.x))},
        "time_s": time.perf_counter() - t0,
    }


# --------------------------------------------------------------------------------------
# the scene's [protocol] type = "shape"
# --------------------------------------------------------------------------------------

NAME = "shape"
KEYS = {"surface": "cylinder", "angle": 1.5 * np.pi, "curvature": None, "eta": "nearest",
        "fit": "least-squares"}
METHOD = "flow"  # which minimum is found matters: the flow unless [solver] method says
VIEW = "x-oblique"  # a shaped cylinder nearly end-on, along its generator (the x axis)


def resolve(t, keys=KEYS):
    """``surface``, ``angle`` (cylinder) or ``curvature`` (sphere, saddle), ``eta``, ``fit``."""
    where = "[protocol]"
    surface = t.get("surface", keys["surface"])
    if not isinstance(surface, str) or not surface:
        raise SceneError(f"{where} surface", f"expected a string, got {show(surface)}")
    if surface not in SURFACES:
        exists = ", ".join(map(repr, SURFACES))
        raise SceneError(f"{where} surface", f"goal surface {surface!r} is not implemented "
                                             f"yet: the goal surfaces are {exists}")
    out = {"surface": surface}
    if surface == "cylinder":
        if "curvature" in t:
            raise SceneError(f"{where} curvature", "the cylinder is set by angle (its radius "
                                                   "follows from the sheet's width)")
        out["angle"] = number(f"{where} angle", t.get("angle", keys["angle"]),
                              lambda x: 0 < x <= 2 * np.pi, "an angle in (0, 2 pi] (radians)")
    else:
        if "angle" in t:
            raise SceneError(f"{where} angle", f"applies only to surface 'cylinder', not "
                                               f"{surface!r} (give curvature)")
        if "curvature" not in t:
            raise SceneError(f"{where} curvature", f"missing: surface {surface!r} needs a "
                                                   "curvature (sphere: 1 / R; saddle: c in "
                                                   "z = c (x^2 - y^2))")
        out["curvature"] = positive(f"{where} curvature", t["curvature"])
    out.update(_resolve_eta(where, t, surface))
    return out


def _resolve_eta(where, t, surface):
    """``eta`` and ``fit`` (the non-defaults for the cylinder only)."""
    out = {"eta": choice(f"{where} eta", t.get("eta", KEYS["eta"]), eta.ETA_DISTANCES),
           "fit": choice(f"{where} fit", t.get("fit", KEYS["fit"]), eta.ETA_FITS)}
    for key in ("eta", "fit"):
        if surface != "cylinder" and out[key] != KEYS[key]:
            raise SceneError(f"{where} {key}", f"{out[key]!r} is implemented for the cylinder "
                                               f"only; surface {surface!r} takes {KEYS[key]!r}")
    return out


def check(scene, n_nodes):
    """A builder lattice, free: no constraints and no loads (also for springback)."""
    if scene["lattice"]["type"] == "mesh":
        raise SceneError("[lattice] type", "protocol 'shape' needs a builder lattice "
                                           "(equilateral, random or puckered), not 'mesh'")
    for name in ("constraints", "loads"):
        if any(v for v in scene[name].values()):
            raise SceneError(f"[{name}]", f"protocol 'shape' takes no {name}: remove them "
                                          "or use [protocol] type = 'relax'")


def shaped(scene, opts):
    """:func:`shape` of a scene's lattice onto its ``[protocol]`` goal (springback: the
    cylinder of ``[protocol] angle``), every relaxation with the relax options ``opts``."""
    p = scene["protocol"]
    try:
        return shape(build_lattice(scene), angle=p.get("angle"),
                     surface=p.get("surface", "cylinder"), curvature=p.get("curvature"),
                     eta_distance=p.get("eta", "nearest"), eta_fit=p.get("fit", "least-squares"),
                     **bending_options(scene), edge_springs=scene["energy"]["edge_springs"],
                     noise=scene["start"]["noise"], seed=scene["start"]["seed"], **opts)
    except GoalError as err:  # e.g. a sphere cap beyond a hemisphere for this sheet
        raise SceneError(f"[protocol] {err.parameter}", str(err).split(": ", 1)[1]) from None


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Shape the sheet: ``eta``, ``eta_distance``, ``eta_fit``, ``R``, ``angle``, ``surface``,
    ``curvature``, ``energy_flat``, the fitted curvatures (``nit``, ``nfactor``, ``nfev`` and
    the other counts sum every relaxation: the flat one, its edge-spring reference, the
    shaped one). The PNG shows the goal surface too (:func:`picture`)."""
    r = shaped(scene, relax_options(scene, callback))
    flat, shaped_ = r["flat"], r["shaped"]
    out = relax_summary(shaped_ if flat.converged else flat)
    fit = {k: [float(c) for c in v] for k, v in r["fit_curvatures"].items()}
    out.update(energy=float(r["energy"]), grad_norm=float(r["grad_norm"]), **r["counts"],
               **{k: int(flat.get(k, 0) + shaped_.get(k, 0)) for k in ("nflow", "nreject")
                  if k in out},
               converged=bool(r["converged"]), eta=float(r["eta"]),
               eta_distance=r["eta_distance"], eta_fit=r["eta_fit"],
               R=None if r["R"] is None else float(r["R"]),
               angle=None if r["angle"] is None else float(r["angle"]),
               surface=scene["protocol"]["surface"], curvature=float(r["curvature"]),
               energy_flat=float(r["energy_flat"]), fit_curvatures=fit["shaped"],
               fit_curvatures_flat=fit["flat"], fit_curvatures_goal=fit["goal"],
               self_intersecting=bool(r["self_intersecting"]))
    return Outcome(out, r["lattice"], r["model"], r["x"], picture=picture(r))


def picture(r):
    """The PNG's goal surface, moved with the sheet, and its title.

    The goal (:func:`springfem.protocols.goals.goal_mesh`) is where the start was placed,
    moved by the rigid motion that best takes the start onto the relaxed sheet
    (:func:`springfem.analysis.geometry.kabsch`): the free sheet may drift and turn while
    it relaxes, and eta is measured after the same kind of alignment.

    Parameters
    ----------
    r : dict
        What :func:`shape` returns (``goal``, ``x_start``, ``x``, ``eta``).

    Returns
    -------
    dict
        ``goal`` (points (M, 3), triangles (T, 3)) and ``title``: keyword arguments of
        :func:`springfem.io.snapshot_png`.
    """
    points, triangles = goals.goal_mesh(r["goal"], r["x_start"])
    R, t, _ = geometry.kabsch(r["x_start"], r["x"])
    surface = r["goal"]["surface"]
    return {"goal": (points @ R.T + t, triangles),
            "title": f"eta = {r['eta']:.3g}: the relaxed sheet, its springs and the goal "
                     f"{surface} (translucent)"}


def summary(scene, result):
    """The shared lines, then eta and the goal."""
    if result["surface"] == "cylinder":
        line = (f"eta       {result['eta']:.6g} on a {result['surface']} of angle "
                f"{result['angle']:.6g} rad, R = {result['R']:.6g}")
    else:
        line = (f"eta       {result['eta']:.6g} on a {result['surface']} of curvature "
                f"{result['curvature']:.6g}; fitted principal curvatures "
                f"{result['fit_curvatures'][0]:.4g}, {result['fit_curvatures'][1]:.4g}")
    return [*summary_head(scene, result), line]
