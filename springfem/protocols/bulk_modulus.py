"""The bulk-modulus protocol: K = A d^2E/dA^2 of a periodic cell by strains and by pressure.

:func:`bulk_modulus` measures K both by uniform in-plane strains and by the pressure
response (docs/model.md), starting a supercell from its primitive cell's ground state, tiled
(:func:`springfem.analysis.periodic.find_ground_state`); it also reports the linear-response moduli
of :func:`springfem.analysis.periodic.elastic_constants`. Measured (k = a = 1, 2 x 2 cells
stretched by 0 to 0.3 %, both routes, relative error <= 3e-5): equilateral sqrt(3)/2, symmetric
puckered sqrt(3)/6, unrotated puckered 0.26112; the rotated puckered cell is orthotropic, so the
routes differ: 0.12853 (isotropic strain) and 0.05935 (pressure).

The scene's part (``NAME``, ``KEYS``, ``resolve``, ``check``, ``run``, ``summary``; see
:mod:`springfem.protocols`) and :func:`run_bulk_modulus_scene` are at the end of the module;
a scene's ``[solver]`` ``backend``, ``gtol`` and ``maxiter`` reach every cell relaxation.

Examples
--------
>>> from springfem.lattices.cells import equilateral_cell
>>> out = bulk_modulus(equilateral_cell((2, 2)), route="strain", n_points=4)
>>> round(out["K_strain"] / (3**0.5 / 2), 4)
1.0
"""

from __future__ import annotations

import warnings

import numpy as np

from springfem.analysis.periodic import (
    PeriodicWarning,
    elastic_constants,
    find_ground_state,
    relax_cell,
)
from springfem.lattices.cells import box_area, equilateral_cell, puckered_cell
from springfem.protocols.base import Outcome, resolved, sum_counts
from springfem.protocols.checks import SceneError, boolean, choice, integer, number
from springfem.protocols.work import Work, count
from springfem.solvers import linalg

__all__ = ["bulk_modulus", "run_bulk_modulus_scene", "ROUTES", "FIT_WARNING", "MAX_HALVINGS"]

#: Values of ``route`` in :func:`bulk_modulus`.
ROUTES = ("strain", "pressure", "both")

#: Relative rms residual of a fit above which :func:`bulk_modulus` halves its range (and
#: warns).
FIT_WARNING = 1e-2
#: How many times :func:`bulk_modulus` halves its strain range at most, by default.
MAX_HALVINGS = 3


# --------------------------------------------------------------------------------------
# sampling and fits
# --------------------------------------------------------------------------------------


def _scaled(x, box, factor, pin):
    """Positions and box scaled uniformly in the plane about node ``pin``."""
    x = np.array(x, dtype=float)
    origin = x[0 if pin is None else pin, :2].copy()
    x[:, :2] = origin + factor * (x[:, :2] - origin)
    return x, factor * np.asarray(box, dtype=float)


def _fit(t, y, degree=2):
    """Least-squares polynomial y(t): (coefficients c0, c1, ..., relative rms residual)."""
    c = np.polynomial.polynomial.polyfit(t, y, degree)
    res = y - np.polynomial.polynomial.polyval(t, c)
    span = np.ptp(y)
    rel = float(np.sqrt(np.mean(res**2)) / span) if span > 0 else 0.0
    return c, rel


def _sampled_changes(max_strain, n_points, tension_only):
    """Relative area changes d_i of the fits and the polynomial degree (see bulk_modulus)."""
    if tension_only:  # area changes in [0, d_max]; a cubic fit keeps the curvature exact
        return np.linspace(0.0, (1 + max_strain) ** 2 - 1, int(n_points)), 3
    d_max = 1 - (1 - max_strain) ** 2  # |strain| <= max_strain on both sides
    return np.linspace(-d_max, d_max, int(n_points)), 2  # the cubic term drops out


def _strain_route(cell, ground, d, degree, opts):
    """E(A) at areas A0 (1 + d_i), inside relaxed with the box fixed; K = A0 d^2E/dA^2."""
    xg, Lg = ground.x, ground.box
    A0 = box_area(Lg)
    fixed, E, runs = None, [], []
    for di in d:
        x0, L0 = _scaled(xg, Lg, np.sqrt(1 + di), 0)
        r = relax_cell(cell, "fixed", x0=x0, box0=L0, problem=fixed, **opts)
        fixed = r.problem
        runs.append(r)
        E.append(r.spring_energy)
    c, residual = _fit(A0 * d, np.array(E), degree)
    return {"K_strain": float(2 * c[2] * A0), "fit_residual_strain": residual,
            "strain_areas": (A0 * (1 + d)).tolist(),
            "strain_energies": [float(e) for e in E]}, runs


def _pressure_route(cell, ground, d, degree, K_est, opts):
    """A(P) minimising E + P A over positions and box; K = -A0 / (dA/dP) at P = 0."""
    if not (np.isfinite(K_est) and K_est > 0):
        K_est = float(np.mean(cell.stiffness))
    P = -d * K_est  # P < 0 stretches
    A, runs = [], []
    for Pi in P:
        r = relax_cell(cell, "free", x0=ground.x, box0=ground.box, pressure=Pi,
                       problem=ground.problem, **opts)
        runs.append(r)
        A.append(r.area)
    c, residual = _fit(P, np.array(A), degree)
    return {"K_pressure": float(-box_area(ground.box) / c[1]), "fit_residual_pressure": residual,
            "pressures": P.tolist(), "pressure_areas": [float(v) for v in A]}, runs


def bulk_modulus(cell, route="both", max_strain=3e-3, n_points=7, *, tension_only=True,
                 halvings=MAX_HALVINGS, noise=1e-3, pop=0.02, seed=0, backend=None, gtol=1e-10,
                 maxiter=1000, ground=None, **problem_options):
    """Bulk modulus K of a periodic cell by uniform strains and/or by pressure.

    1. Ground state (:func:`find_ground_state`): relax positions and box (``box="free"``,
       node 0 pinned) from the cell's nodes with the apexes (point data ``apex``; every node
       if the cell has none) lifted by ``pop a`` plus seeded out-of-plane noise of rms
       ``noise a``, so that all apexes pop to the same side; a cell of several primitive
       cells starts from its primitive cell's ground state, tiled.
    2. ``route="strain"``: areas ``A_i = A0 (1 + d_i)``, ``d_i`` evenly spaced for in-plane
       strains from 0 to ``+max_strain`` (stretching only, the default) or symmetric about 0
       with ``|strain| <= max_strain`` (``tension_only=False``); the box is scaled by
       ``sqrt(1 + d_i)``, positions with it as the start; relax the inside with the box
       fixed; fit ``E(A)`` with a polynomial about ``A0`` (a cubic for stretched states, a
       quadratic for symmetric ones, whose cubic term drops out of the curvature) and take
       ``K = A0 d^2E/dA^2`` at ``A0``.
    3. ``route="pressure"``: minimise ``E + P A`` over positions and box for ``n_points``
       pressures ``P_i = -K_est d_i`` (``K_est`` the linear-response pressure modulus of
       :func:`elastic_constants`, so the area changes match the strain route's); fit
       ``A(P)`` the same way and take ``K = -A0 / (dA/dP)`` at ``P = 0``.
    4. When a fit's relative rms residual exceeds ``FIT_WARNING`` (1e-2), the response is not
       smooth over the range (typically the cell left the ground state's branch: it buckled),
       so both routes are repeated with ``max_strain`` halved, at most ``halvings`` times;
       every halving is reported by a :class:`PeriodicWarning` line, and by
       ``max_strain_used`` and ``strain_ranges`` in the result. A fit still not smooth at the
       last range warns too.

    The two routes agree for elastically isotropic cells (all 3-fold symmetric lattices:
    equilateral, symmetric and unrotated puckered). The rotated puckered cell is
    orthotropic: isotropic strain measures ``(C11 + C22 + 2 C12) / 4``, pressure
    ``1 / (S11 + S22 + 2 S12)``; both are in ``elastic_constants`` too.

    Stretching only follows the reference study (strains 0 to +0.3 %): compression can make
    a supercell leave the ground state's branch (it buckles along a soft mode a smaller cell
    cannot represent; the larger the cell, the smaller the strain that does it; the
    unrotated puckered 2 x 2 cell does beyond about 0.2 %).

    Parameters
    ----------
    cell : PeriodicCell
    route : {"strain", "pressure", "both"}
    max_strain : float
        Largest in-plane strain (strain route; also sets the pressure range), before any
        halving.
    n_points : int
        Points of each fit (>= 4 stretching only, >= 3 with ``tension_only=False``, where an
        odd number includes the ground state itself).
    tension_only : bool
        True (default): stretched states only. False: compressions too, symmetrically.
    halvings : int
        Largest number of times the range is halved when a fit is not smooth (0: never).
    noise, pop, seed : float, float, int
        Start of the ground-state search (see 1.).
    backend, gtol, maxiter
        As :func:`relax_cell`.
    ground : RelaxResult, optional
        A ground state from :func:`relax_cell` with ``box="free"`` to start from (skips 1.).
    **problem_options
        Bending options of :class:`springfem.analysis.periodic.PeriodicProblem` (default: springs
        only).

    Returns
    -------
    dict
        ``K_strain``, ``K_pressure`` (units of k; None for a route not run),
        ``area`` (the box's area ``A0`` at the ground state), ``area_per_cell``
        (``A0 / (n1 n2)``, per primitive cell), ``ground_energy`` (of the whole box),
        ``fit_residual`` (the largest relative rms residual of the fits run at the range
        used), ``fit_residual_strain``, ``fit_residual_pressure``, ``max_strain_used`` (the
        range of the reported fits), ``strain_ranges`` (``[max_strain, fit_residual]`` of
        every range tried, in order), the fitted points (``strain_areas``,
        ``strain_energies``, ``pressures``, ``pressure_areas``), ``K_strain_linear``,
        ``K_pressure_linear`` and ``elastic_constants`` (3 x 3 list) from
        :func:`elastic_constants` at the ground state, ``converged`` (every relaxation),
        ``n_relax``, the counts of those relaxations summed (``nit``, ``nfactor``,
        ``nsolve``, ``nfev``, ``njev``, ``nhev``), ``n_nodes``, ``n_springs``, ``cells``,
        and the ground state ``x`` (N, 3) and ``box`` (2, 3).

    Examples
    --------
    >>> out = bulk_modulus(equilateral_cell(), route="both", n_points=4)
    >>> [round(out[key] / (3**0.5 / 2), 4) for key in ("K_strain", "K_pressure")]
    [1.0, 1.0]
    >>> out["max_strain_used"]
    0.003
    """
    if route not in ROUTES:
        raise ValueError(f"route must be one of {ROUTES}, got {route!r}")
    if not (np.isfinite(max_strain) and 0 < max_strain < 0.1):
        raise ValueError(f"max_strain must be in (0, 0.1), got {max_strain!r}")
    if int(n_points) != n_points or n_points < 3 + bool(tension_only):
        raise ValueError(f"n_points must be an integer >= {3 + bool(tension_only)}, "
                         f"got {n_points!r}")
    if int(halvings) != halvings or halvings < 0:
        raise ValueError(f"halvings must be an integer >= 0, got {halvings!r}")
    opts = {"backend": backend, "gtol": gtol, "maxiter": maxiter, **problem_options}
    if ground is None:
        ground = find_ground_state(cell, noise=noise, pop=pop, seed=seed, **opts)
    runs = [ground]
    try:
        lin = elastic_constants(cell, ground.x, ground.box, backend=backend, **problem_options)
    except linalg.NotPositiveDefinite:
        lin = {"C": np.full((3, 3), np.nan), "K_strain": np.nan, "K_pressure": np.nan}
    strain, tried = float(max_strain), []
    for attempt in range(int(halvings) + 1):
        d, degree = _sampled_changes(strain, n_points, tension_only)
        out = {"K_strain": None, "K_pressure": None, "fit_residual_strain": None,
               "fit_residual_pressure": None}
        if route in ("strain", "both"):
            fit, r = _strain_route(cell, ground, d, degree, opts)
            out.update(fit)
            runs += r
        if route in ("pressure", "both"):
            fit, r = _pressure_route(cell, ground, d, degree, lin["K_pressure"], opts)
            out.update(fit)
            runs += r
        residual = max(v for v in (out["fit_residual_strain"], out["fit_residual_pressure"])
                       if v is not None)
        tried.append([strain, residual])
        if residual <= FIT_WARNING or attempt == halvings:
            break
        warnings.warn(f"bulk_modulus: relative fit residual {residual:.2g} at max_strain "
                      f"{strain:.3g}: the response is not smooth (the cell probably left the "
                      f"ground state's branch); halving the range to {strain / 2:.3g}",
                      PeriodicWarning, stacklevel=2)
        strain /= 2
    if residual > FIT_WARNING:
        warnings.warn(f"bulk_modulus: relative fit residual {residual:.2g} at max_strain "
                      f"{strain:.3g}: the response is not quadratic, the cell probably left "
                      "the ground state's branch (buckled); try a smaller max_strain",
                      PeriodicWarning, stacklevel=2)
    n_cells = cell.cells[0] * cell.cells[1]
    out.update(K_strain_linear=lin["K_strain"], K_pressure_linear=lin["K_pressure"],
               elastic_constants=lin["C"].tolist(), area=box_area(ground.box),
               area_per_cell=box_area(ground.box) / n_cells,
               ground_energy=float(ground.spring_energy), fit_residual=residual,
               max_strain_used=strain, strain_ranges=tried,
               converged=all(r.converged for r in runs), n_relax=len(runs),
               **sum_counts(*runs),
               n_nodes=cell.n_nodes, n_springs=cell.n_springs, cells=list(cell.cells),
               x=ground.x, box=ground.box)
    return out


# --------------------------------------------------------------------------------------
# the scene entry point (scene-facing: keep this block last)
# --------------------------------------------------------------------------------------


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
    if solver.get("subproblem") not in (None, "exact"):
        raise SceneError("[solver] subproblem", "protocol 'bulk-modulus' relaxes its cells "
                                                "with the 'exact' subproblem only")


def work(p, n_nodes):
    """``n_points`` stretched (or pressed) cells per route, each relaxed and kept."""
    n = p["n_points"]
    return Work(steps=n, states=2 * n, keys="[protocol] n_points",
                how=f"{count(n)} strains per route", fewer="give fewer points")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """``K_strain``, ``K_pressure`` and the rest of
    :func:`run_bulk_modulus_scene`; no files."""
    return Outcome(run_bulk_modulus_scene(scene))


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



def _scene_cell(lat, k):
    typ = lat.get("type", "equilateral")
    cells = lat.get("cells", (1, 1))
    a = lat.get("a", 1.0)
    if typ == "equilateral":
        return equilateral_cell(cells, a=a, k=k)
    if typ == "puckered":
        return puckered_cell(cells, a_m=lat.get("a_m", 1.05), a_l=lat.get("a_l", 1.15),
                             rotate=lat.get("rotate", True), a=a, k=k)
    raise ValueError(f"[lattice] type: periodic cells exist for 'equilateral' and 'puckered', "
                     f"not {typ!r}")


def run_bulk_modulus_scene(scene):
    """Run the ``bulk-modulus`` protocol of a scene; return its JSON dict.

    Parameters
    ----------
    scene : Scene
        A scene resolved by :func:`springfem.scene.load_scene` with ``[protocol] type =
        "bulk-modulus"`` (:func:`springfem.scene.run_scene` takes a plain dict or a file);
        absent keys take the defaults shown:

        - ``lattice``: ``type`` (``"equilateral"`` or ``"puckered"``), ``periodic = true``
          (required), ``cells = [1, 1]`` (primitive cells along L1, L2), ``a = 1.0``; for
          puckered ``a_m = 1.05``, ``a_l = 1.15``, ``rotate = true`` (the symmetric cell is
          ``a_m = a_l, rotate = false``). ``rows`` / ``cols`` are not used.
        - ``energy``: ``k = 1.0``, ``bending = "none"`` (``"paper"`` with ``C`` or
          ``"dihedral"`` with ``k_theta`` are passed on); ``edge_springs`` must be 0.
        - ``protocol``: ``type = "bulk-modulus"``, ``route = "both"``
          (``"strain"``, ``"pressure"``), ``max_strain = 3e-3``, ``n_points = 7``,
          ``tension_only = true`` (``false``: compressions too; see :func:`bulk_modulus`).
        - ``start`` (optional): ``noise = 1e-3``, ``seed = 0``.
        - ``solver`` (optional): ``backend`` (``"cholmod"`` / ``"scipy"``), ``gtol = 1e-10``,
          ``maxiter = 1000``; the cells relax with Newton only (see :func:`check`).

    Returns
    -------
    dict
        JSON-able: ``K_strain``, ``K_pressure`` (null for a route not run), ``area_per_cell``,
        ``ground_energy``, ``fit_residual``, ``converged``, ``n_nodes``, ``n_springs``,
        ``cells``, ``route``, ``max_strain`` (asked for), ``max_strain_used`` (of the fits
        reported, after any halving), ``strain_ranges`` (``[max_strain, fit_residual]`` of
        every range tried), ``tension_only``, ``box`` (2 x 3 list, the ground-state lattice
        vectors), ``area`` (of the whole box), ``K_strain_linear``, ``K_pressure_linear``
        (the Hessian's linear response at the ground state, see :func:`elastic_constants`),
        and ``nit``, ``nfactor``, ``nsolve``, ``nfev``, ``njev``, ``nhev``: the counts of
        every cell relaxation, summed.

    Examples
    --------
    >>> from springfem.scene import load_scene
    >>> out = run_bulk_modulus_scene(load_scene({
    ...     "lattice": {"type": "equilateral", "periodic": True},
    ...     "protocol": {"type": "bulk-modulus", "route": "strain", "n_points": 4}}))
    >>> round(out["K_strain"], 4), out["K_pressure"], out["n_nodes"], out["max_strain_used"]
    (0.866, None, 1, 0.003)
    """
    scene = resolved(scene)
    lat, energy, proto = scene["lattice"], scene["energy"], scene["protocol"]
    start, solver = scene["start"], scene["solver"]
    opts = {}
    if energy["bending"] != "none":
        opts = {"bending": energy["bending"], "C": energy.get("C"),
                "k_theta": energy.get("k_theta")}
    cell = _scene_cell(lat, energy["k"])
    route, max_strain, tension_only = proto["route"], proto["max_strain"], proto["tension_only"]
    r = bulk_modulus(cell, route=route, max_strain=max_strain, n_points=proto["n_points"],
                     tension_only=tension_only, noise=start["noise"], seed=start["seed"],
                     backend=solver.get("backend"), gtol=solver["gtol"],
                     maxiter=solver["maxiter"], **opts)
    keys = ("K_strain", "K_pressure", "area_per_cell", "ground_energy", "fit_residual",
            "converged", "n_nodes", "n_springs", "cells", "area", "K_strain_linear",
            "K_pressure_linear")
    out = {key: r[key] for key in keys}
    out.update(**sum_counts(r), route=route, max_strain=float(max_strain),
               max_strain_used=float(r["max_strain_used"]), strain_ranges=r["strain_ranges"],
               tension_only=bool(tension_only), box=r["box"].tolist())
    return out
