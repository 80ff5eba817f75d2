"""The multilevel start of Newton: the sheet's large-scale shape from coarser copies of it.

A prestrained sheet relaxed from flat travels far before it reaches a minimum: from the
plane to its large-scale shape (a saddle, for rest lengths that grow towards the rim),
along a shallow valley that Newton follows one bounded step at a time, successive steps
pointing much the same way for hundreds of iterations (a 5041-node plane needs over a
thousand). The path of a coarse copy of the sheet is as long in space but takes far fewer
and cheaper iterations. So :func:`multilevel_start` relaxes the coarsest copy first
(:func:`springfem.lattices.coarsen.coarsen`, down to about :data:`COARSEST` nodes),
prolongs its shape to the next finer copy, relaxes that, and so on; the fine sheet starts
from the shape found one level up, as the coarse correction of a full-approximation
multigrid cycle (Brandt 1977):

    x_fine = x0_fine + P (x_coarse - x0_coarse),

``x0`` the start injected at every level, ``P`` the prolongation, so that the start's
fine-scale detail stays and only the large-scale shape changes.

Each coarse level has the fine sheet's rest metric and its bending energy scaled by
``(a_coarse / a)^2``, the ratio its own lattice spacing would give: at every level bending
holds the same weight against stretching at the lattice scale, which keeps the coarse
wrinkles as long as their lattice allows. The levels are starts, not models of the sheet:
their minima differ from the fine one and only the fine relaxation's result counts.
"""

from __future__ import annotations

import numpy as np

from springfem.elements.hinges import dihedral_angle
from springfem.energy.constraints import Constraints
from springfem.energy.model import Model, force_unit
from springfem.energy.problem import Problem
from springfem.errors import InputError
from springfem.lattices.coarsen import coarsen
from springfem.progress import stage

__all__ = ["multilevel_start", "hierarchy", "coarse_model", "restrict_constraints", "COARSEST"]

#: Coarsening stops at or below this many nodes.
COARSEST = 150
#: ... or after this many levels, or when a level keeps more than 80 % of its nodes.
MAX_LEVELS = 8


def hierarchy(lattice, coarsest=COARSEST):
    """Successive coarsenings of ``lattice``, finest first.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
    coarsest : int
        Stop at or below this many nodes.

    Returns
    -------
    list of springfem.lattices.coarsen.Coarsening
        Empty when ``lattice`` is already small enough.
    """
    levels, lat = [], lattice
    while lat.n_nodes > coarsest and len(levels) < MAX_LEVELS:
        c = coarsen(lat)
        if c.lattice.n_nodes > 0.8 * lat.n_nodes:
            break
        levels.append(c)
        lat = c.lattice
    return levels


def coarse_model(model, lattice):
    """The energy of ``model`` on a coarse ``lattice``: same bending kind and offset,
    bending constants times ``(lattice.a / model.lattice.a)^2``.

    A per-hinge ``k_theta`` enters by its mean; dihedral rest angles are measured on the
    coarse lattice's points when the model's are those of its own points (the default),
    else their mean is used.
    """
    scale = (lattice.a / model.lattice.a) ** 2
    if model.bending == "paper":
        return Model(lattice, "paper", C=model.C * scale, offset=model.offset)
    if model.bending == "dihedral":
        fine = model.lattice
        own = dihedral_angle(fine.points[fine.hinges()]) if fine.n_triangles > 1 else 0.0
        theta0 = None if np.allclose(model.theta0, own) else float(np.mean(model.theta0))
        return Model(lattice, "dihedral", k_theta=float(np.mean(model.k_theta)) * scale,
                     theta0=theta0)
    return Model(lattice)


def restrict_constraints(constraints, nodes, n_fine):
    """``constraints`` on the coarse nodes ``nodes`` (fine indices) that carry one."""
    if constraints is None or constraints.empty:
        return None
    index = np.full(n_fine, -1)
    index[nodes] = np.arange(len(nodes))

    def kept(group):
        return {int(index[i]): v for i, v in group.items() if index[i] >= 0}

    fixed = [int(index[i]) for i in constraints.fixed if index[i] >= 0]
    return Constraints(fixed=fixed, lines=kept(constraints.lines),
                       planes=kept(constraints.planes), prescribed=kept(constraints.prescribed))


def multilevel_start(problem, u0, relax_level, gtol_abs, coarsest=COARSEST):
    """Unknowns of ``problem`` that start from the shape its coarse copies relax to.

    Parameters
    ----------
    problem : springfem.energy.problem.Problem
        The fine problem (a model of springs and hinges, with its constraints).
    u0 : ndarray, shape (n,)
        Its start.
    relax_level : callable
        ``relax_level(coarse_problem, gtol_abs, callback) -> RelaxResult``: how each
        coarse level is relaxed (the same method and options as the fine run), from
        ``u = 0``, its base state.
    gtol_abs : float
        The fine run's tolerance (energy / length); each level stops at the same
        tolerance relative to its own force unit k a.
    coarsest : int
        Coarsening stops at or below this many nodes.

    Returns
    -------
    u : ndarray, shape (n,)
    levels : list of dict
        Per coarse level, coarsest first: ``nodes``, ``nit``, ``nfactor``, ``converged``.

    Raises
    ------
    InputError
        For a prebuilt problem, or a model with terms beyond springs and hinges.
    ValueError
        For a sheet that cannot be coarsened (:func:`~springfem.lattices.coarsen.coarsen`).
    """
    if not isinstance(getattr(problem, "problem", problem), Problem):
        raise InputError("multilevel", "needs a model to coarsen, not a prebuilt problem")
    model = problem.model
    if model.extra_terms or model.contact is not None:
        raise InputError("multilevel", "needs a model of springs and hinges only (this one "
                         "has extra terms or contact): relax it without multilevel")
    levels = hierarchy(model.lattice, coarsest)
    x0, constraints = [problem.full(u0)], [problem.constraints]
    for c in levels:
        x0.append(x0[-1][c.nodes])
        constraints.append(restrict_constraints(constraints[-1], c.nodes, len(x0[-2])))
    relative = gtol_abs / force_unit(model)
    report, x = [], None
    for j in range(len(levels), 0, -1):
        c = levels[j - 1]
        cm = coarse_model(model, c.lattice)
        cp = Problem(cm, x0[j] if x is None else x, constraints[j])
        with stage(f"coarse {c.lattice.n_nodes} nodes") as shown:
            res = relax_level(cp, relative * force_unit(cm),
                              shown.callback if shown.shown else None)
        report.append({"nodes": c.lattice.n_nodes, "nit": int(res.nit),
                       "nfactor": int(res.nfactor), "converged": bool(res.converged)})
        x = x0[j - 1] + c.prolongation @ (np.asarray(res.x) - x0[j])
    if x is None:
        return np.array(u0, dtype=float), report
    return problem.reduce((x - problem.x_base).ravel()), report
