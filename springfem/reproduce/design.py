"""Designing a lattice for a goal: search a family's parameters for the lowest mean eta.

A user who wants a sheet that remembers a given shape at a given size asks: which
parameters of a lattice family (the pyramids' excess, a hierarchical sheet's levels, ratio
and amplitude, a random sheet's spread) make eta smallest? :func:`design` answers by
measurement:

1. ``budget`` candidates are drawn by a scrambled Latin hypercube over the family's
   parameter box (:data:`FAMILIES`; ``seed`` fixes them), plus the plain lattices (random and
   puckered) as the baseline;
2. each is shaped ``realisations`` times (start seeds, and lattice seeds for random
   families) by the gradient flow (:func:`design_task`: edge springs 0.1, paper bending),
   the evaluations running on ``executor`` (a Dask cluster, as ``springfem sweep``);
3. the best candidate and the best plain lattice are then measured again on as many *new*
   seeds, so that the comparison is not biased by having picked the lowest of many noisy
   means (the winner's curse), and compared in units of their combined standard error.

Every evaluation is a record of a results directory (:class:`springfem.runs.store.Store`)
when ``out`` is given: the search's history, resumed where it stopped when run again with
the same options, refused (naming what changed) with other ones.
"""

from __future__ import annotations

import math
from numbers import Integral

import numpy as np
from scipy.stats import qmc

from springfem import lattices
from springfem.protocols.shape import shape
from springfem.runs import ensemble
from springfem.runs.store import Store

__all__ = ["FAMILIES", "PLAIN", "design", "design_task", "candidates"]

#: Family -> {parameter: (low, high, scale)}; scale "log" or "lin" for a number, or a tuple
#: of choices.
FAMILIES = {
    "pyramids": {"scale": (0.05, 2.0, "log")},
    "hierarchical": {"levels": (1, 2), "ratio": (2.0, 5.0, "lin"),
                     "amplitude": (0.25, 2.0, "log")},
    "random": {"spread": (0.02, 0.3, "log")},
}

#: The plain lattices a design is compared with.
PLAIN = ("random", "puckered")

#: Seeds of the validation ensemble start here (the search uses 0 .. realisations - 1).
VALIDATION_SEED = 10_000


def _lattice(family, params, n, lattice_seed):
    if family == "pyramids":
        return lattices.puckered_scaled(n, n, params["scale"])
    if family == "hierarchical":
        levels = int(params["levels"])
        return lattices.hierarchical(n, n, levels, params["ratio"],
                                     [params["amplitude"]] * levels)
    if family == "random":
        return lattices.random(n, n, spread=params.get("spread", 0.1), seed=lattice_seed)
    if family == "puckered":
        return lattices.puckered(n, n)
    raise ValueError(f"family must be one of {(*FAMILIES, *PLAIN)}, got {family!r}")


def design_task(params):
    """Shape one sheet of a candidate and return its eta (an ensemble task).

    Parameters
    ----------
    params : dict
        ``family``, the family's parameters (:data:`FAMILIES`; none for ``puckered``), ``n``,
        ``seed`` (start noise and, for random families, the lattice), ``surface``,
        ``angle`` (cylinder) or ``curvature`` (sphere, saddle).

    Returns
    -------
    dict
        ``eta``, ``converged``, ``nit``, ``time_s``.
    """
    seed = int(params["seed"])
    lat = _lattice(params["family"], params, int(params["n"]),
                   seed if params["family"] == "random" else 0)
    goal = ({"angle": params["angle"]} if params["surface"] == "cylinder"
            else {"curvature": params["curvature"]})
    r = shape(lat, surface=params["surface"], edge_springs=0.1, seed=seed, **goal)
    return {"eta": float(r["eta"]), "converged": bool(r["converged"]), "nit": int(r["nit"]),
            "time_s": float(r["time_s"])}


def candidates(family, budget, seed=0):
    """``budget`` parameter sets of ``family``, a scrambled Latin hypercube over its box.

    Returns
    -------
    list of dict
        Numbers rounded to 4 significant digits (so that a candidate's record id is stable).
    """
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {tuple(FAMILIES)}, got {family!r}")
    space = FAMILIES[family]
    u = qmc.LatinHypercube(d=len(space), seed=seed).random(budget)
    out = []
    for row in u:
        c = {}
        for x, (name, spec) in zip(row, space.items()):
            if len(spec) == 3 and spec[2] in ("log", "lin"):
                lo, hi, kind = spec
                v = lo * (hi / lo) ** x if kind == "log" else lo + (hi - lo) * x
                c[name] = float(f"{v:.4g}")
            else:
                c[name] = spec[min(int(x * len(spec)), len(spec) - 1)]
        out.append(c)
    return out


def _check(n, realisations, budget):
    for name, v, lo in (("n", n, 4), ("realisations", realisations, 2), ("budget", budget, 1)):
        if isinstance(v, bool) or not isinstance(v, Integral) or v < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")


def design(family, n, *, surface="cylinder", angle=1.5 * math.pi, curvature=None,
           realisations=4, budget=8, seed=0, executor=None, out=None, fresh=False,
           callback=None):
    """Search ``family``'s parameters for the lowest mean eta on a goal.

    Parameters
    ----------
    family : {"pyramids", "hierarchical", "random"}
    n : int
        Sheet side (n x n builder sheets), >= 4.
    surface : {"cylinder", "sphere", "saddle"}
    angle : float
        Cylinder angle (rad).
    curvature : float, optional
        Sphere (1 / R) or saddle (c) curvature, 1 / a.
    realisations : int
        Shapings per candidate (>= 2, for a standard error).
    budget : int
        Candidates of the family (the plain lattices come on top).
    seed : int
        Of the candidates' Latin hypercube.
    executor : object, optional
        Runs the shapings (``map``), e.g. a :class:`springfem.runs.executor.DaskExecutor`.
    out : path-like, optional
        A results directory for every evaluation (resumed when run again).
    fresh : bool
        Start ``out`` again.
    callback : callable, optional
        ``callback(done, total)`` after each candidate.

    Returns
    -------
    dict
        ``candidates`` (list of dicts: ``family``, parameters, ``eta_mean``, ``eta_se``,
        ``converged``, sorted by ``eta_mean``), ``best`` and ``best_plain`` (the two, with
        their validation ensembles ``validated_mean``, ``validated_se``), and ``difference_se``:
        (plain - best) / combined SE of the validated means (positive: the design is better).
    """
    _check(n, realisations, budget)
    goal = {"surface": surface, "angle": angle if surface == "cylinder" else None,
            "curvature": None if surface == "cylinder" else curvature}
    if surface != "cylinder" and curvature is None:
        raise ValueError(f"a {surface} goal needs a curvature")
    pool = [{"family": family, **c} for c in candidates(family, budget, seed)]
    pool += [{"family": p} for p in PLAIN]
    store = None
    if out is not None:
        spec = {"design": {"family": family, "n": n, **goal, "realisations": realisations,
                           "budget": budget, "seed": seed}}
        store = Store.open(out, spec, fresh=fresh)
    try:
        rows = []
        for k, cand in enumerate(pool):
            rows.append(_evaluate(cand, n, goal, range(realisations), executor, store))
            if callback is not None:
                callback(k + 1, len(pool) + 2)
        designed = sorted((r for r in rows if r["family"] == family), key=_by_mean)
        plain = sorted((r for r in rows if r["family"] in PLAIN), key=_by_mean)
        best, best_plain = dict(designed[0]), dict(plain[0])
        fresh_seeds = range(VALIDATION_SEED, VALIDATION_SEED + realisations)
        for k, r in enumerate((best, best_plain)):
            v = _evaluate(_params_of(r), n, goal, fresh_seeds, executor, store)
            r["validated_mean"], r["validated_se"] = v["eta_mean"], v["eta_se"]
            if callback is not None:
                callback(len(pool) + k + 1, len(pool) + 2)
    finally:
        if store is not None:
            store.close()
    se = math.hypot(best["validated_se"], best_plain["validated_se"])
    diff = (best_plain["validated_mean"] - best["validated_mean"]) / se if se > 0 else math.nan
    return {"candidates": sorted(rows, key=_by_mean), "best": best, "best_plain": best_plain,
            "difference_se": diff, "n": n, **goal, "realisations": realisations}


def _by_mean(r):
    return (not np.isfinite(r["eta_mean"]), r["eta_mean"])


def _params_of(row):
    return {k: v for k, v in row.items() if not k.startswith("eta_") and k != "converged"}


def _evaluate(cand, n, goal, seeds, executor, store):
    """Mean eta of one candidate over ``seeds``; tasks with a record in ``store`` are read,
    the others written there as they finish."""
    base = {**cand, "n": n, **{k: v for k, v in goal.items() if v is not None}}
    tasks = [{**base, "seed": s} for s in seeds]
    results = ensemble.run(design_task, tasks, executor=executor, merge=False, store=store)
    s = ensemble.stats([r["eta"] for r in results])
    return {**cand, "eta_mean": s["mean"], "eta_se": s["se"],
            "converged": sum(bool(r["converged"]) for r in results)}
