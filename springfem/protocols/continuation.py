"""Pseudo-arc-length continuation of equilibria under a growing load, through limit points.

The equilibria of ``E(x) - lambda f . x`` form a path in (u, lambda), u the unknowns left by
the constraints. Load control fails at a limit point (snap-through: dlambda/ds changes
sign, the Hessian becomes singular); following the arc length s of the path does not
(Riks 1979; Crisfield 1981). Each step predicts along the unit tangent t of the path and
corrects by Newton on the bordered system

    [ H     -F ] [du]      [ g - lambda F                     ]
    [ t_u^T t_l ] [dl] = - [ t . ((u, l) - (u_k, l_k)) - ds ]

which stays regular at limit points. The lowest Hessian eigenvalue is recorded along the
path; limit points are where dlambda/ds changes sign. Every point of the path can be written
as a PVD series (``series=``).
"""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from springfem.energy.constraints import Constraints
from springfem.energy.problem import Problem
from springfem.protocols.base import Outcome, constraints, gtol_abs, run_relax, summary_head
from springfem.protocols.checks import SceneError, integer, node_list, positive, vector
from springfem.protocols.stepwise import StepReport, Steps, run_stepwise
from springfem.protocols.work import Work, count
from springfem.solvers.spectrum import lowest_modes

__all__ = ["continuation"]


def continuation(model, x0, nodes, direction, *, constraints=None, ds=0.05, steps=200,
                 max_load=None, max_displacement=None, tol=1e-10, max_newton=25,
                 series=None, callback=None, checkpoint=None, progress=None):
    """Trace the equilibrium path of ``model`` under point loads ``lambda * direction``.

    Parameters
    ----------
    model : springfem.Model
        Internal energy (the load is added here, not in the model).
    x0 : array_like, shape (N, 3)
        An equilibrium at zero load (the start of the path).
    nodes : array_like of int
        Loaded nodes.
    direction : array_like, shape (3,) or (len(nodes), 3)
        Force per unit load on each loaded node (units of k a per unit lambda).
    constraints : springfem.Constraints, optional
        Supports; they should remove the rigid motions.
    ds : float
        Arc-length step in the (u, lambda) space (units of a, with lambda scaled the same).
    steps : int
        Maximum number of steps.
    max_load, max_displacement : float, optional
        Stop when |lambda| or the largest node displacement exceeds these.
    tol : float
        Corrector tolerance on the residual max-norm (units of k a).
    max_newton : int
        Corrector iterations per step; a step that does not converge is halved.
    series : str or Path, optional
        A ``.pvd`` path: every point of the path is written there, one frame per point
        (point 0 the start; time = point index), with point data ``displacement`` from the
        start and ``applied_force`` (lambda times the force per unit load, units of k a)
        (:func:`springfem.io.write_series`).
    callback : callable, optional
        Called after every step (resumed ones too) with a
        :class:`springfem.protocols.stepwise.StepReport` whose ``nit`` is the number of
        steps done, ``load`` is lambda and ``lowest_eigenvalue`` the lowest Hessian
        eigenvalue there (``quantities`` is ``{"load": lambda}``; ``energy`` and
        ``grad_norm`` are NaN), e.g. a :class:`springfem.runs.progress.Progress`; returning
        True ends the path there.
    checkpoint : str, Path or springfem.io.checkpoint.Checkpoint, optional
        Save every step there, and continue from the saved steps of an earlier run with the
        same inputs (a run that was killed): the path is the same as one uninterrupted
        run. Default: no checkpoints.
    progress : None, bool or file-like
        A bar over the ``steps`` (the most the path may take: it may stop earlier), with
        the load beside it (:mod:`springfem.progress`). None (default): as the code around
        it, off unless turned on; True: on ``sys.stderr``; a stream: there.

    Returns
    -------
    dict
        ``load`` (n,), ``displacement`` (n, len(nodes), 3) of the loaded nodes, ``x``
        (n, N, 3) states, ``arc_length`` (n,), ``lowest_eigenvalue`` (n,), ``limit_points``
        (the path points nearest to where dlambda/ds changes sign), ``limit_loads`` (refined
        by a parabola through the three path points around each), ``converged`` and
        ``series`` (the PVD path or None).
    """
    path = _Path(model, x0, nodes, direction, constraints=constraints, ds=ds, steps=steps,
                 max_load=max_load, max_displacement=max_displacement, tol=tol,
                 max_newton=max_newton)
    # steps, max_load and max_displacement only say where the path stops: not part of the
    # fingerprint, so that a longer run continues a shorter one
    return run_stepwise(path, model, path.x_start, path.F, path.problem.n, ds, tol, max_newton,
                        checkpoint=checkpoint, series=series, callback=callback,
                        progress=progress)


class _Path(Steps):
    """The steps of :func:`continuation`: one point of the path per step.

    The state carried from step to step is the last point ``(u, lam)`` and the tangent ``t``
    there; a step is a predictor along ``t`` and the corrector, with the arc-length step
    halved until the corrector converges (the step fails below ``1e-6 ds``).
    """

    name = "continuation"

    def __init__(self, model, x0, nodes, direction, *, constraints, ds, steps, max_load,
                 max_displacement, tol, max_newton):
        self.nodes = np.atleast_1d(np.asarray(nodes, dtype=np.int64))
        self.problem = problem = Problem(model, x0, constraints or Constraints())
        self.f = f = np.zeros((model.n_nodes, 3))  # force per unit load
        f[self.nodes] = np.broadcast_to(np.asarray(direction, dtype=float),
                                        (len(self.nodes), 3))
        self.F = problem.reduce(f)
        if not np.any(self.F):
            raise ValueError("the load acts only on constrained coordinates")
        self.ds, self.tol, self.max_newton = ds, tol, max_newton
        self.max_load, self.max_displacement = max_load, max_displacement
        self.parameters = range(steps)
        self.u, self.lam = np.zeros(problem.n), 0.0
        _, g, H = problem.evaluate(self.u, 2)
        if np.max(np.abs(g), initial=0.0) > 1e3 * tol:
            raise ValueError("x0 is not an equilibrium at zero load: relax it first")
        self.t = _tangent(H, self.F, None)
        self.x_start = problem.full(self.u)
        self.path = [(self.lam, self.x_start, _lowest(H))]  # (lambda, x, lowest) per point
        self.dl_ds = [self.t[-1]]

    def compute(self, k, parameter):
        """The next point: predict along the tangent, correct; halve the step until it does."""
        u, lam, t, ds = self.u, self.lam, self.t, self.ds
        h = ds
        while True:
            res = _correct(self.problem, self.F, u + h * t[:-1], lam + h * t[-1], u, lam, t, h,
                           self.tol, self.max_newton)
            if res is not None or h < 1e-6 * ds:
                break
            h *= 0.5
        if res is None:
            return None
        u, lam, H = res
        t = _tangent(H, self.F, t)
        return {"u": u, "lam": lam, "t": t, "lowest": _lowest(H)}

    def record(self, k, values):
        """The point on the path; True past ``max_load`` or ``max_displacement``."""
        self.u, self.lam, self.t = values["u"], values["lam"], values["t"]
        x = self.problem.full(self.u)
        self.path.append((self.lam, x, values["lowest"]))
        self.dl_ds.append(self.t[-1])
        moved = np.max(np.abs(x - self.x_start))
        return (self.max_load is not None and abs(self.lam) > self.max_load) or (
            self.max_displacement is not None and moved > self.max_displacement)

    def report(self, k, values):
        """The step number, the load and the lowest Hessian eigenvalue."""
        load = float(values["lam"])
        return StepReport(k + 1, {"load": load}, load=load,
                          lowest_eigenvalue=float(values["lowest"]))

    @cached_property
    def arrays(self):
        """``load``, ``x`` and ``arc_length`` of the path points."""
        load = np.array([p[0] for p in self.path])
        xs = np.array([p[1] for p in self.path])
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(
            np.column_stack([xs.reshape(len(xs), -1), load]), axis=0), axis=1))])
        return load, xs, s

    def frames(self):
        """Every point of the path, with the applied force; PVD time the arc length."""
        load, xs, s = self.arrays
        frames = ({"x": x, "point_data": {"applied_force": lam * self.f}}
                  for lam, x in zip(load, xs))
        return frames, {"times": s, "reference": xs[0]}

    def summary(self, series, failed):
        """The path, and its limit points where dlambda/ds changes sign."""
        load, xs, s = self.arrays
        nodes, dl = self.nodes, np.array(self.dl_ds)
        limits = np.flatnonzero(np.sign(dl[1:]) != np.sign(dl[:-1]))
        limits = np.array([i if abs(dl[i]) < abs(dl[i + 1]) else i + 1 for i in limits],
                          dtype=int)
        return {"load": load, "x": xs, "displacement": xs[:, nodes] - xs[0, nodes],
                "arc_length": s, "lowest_eigenvalue": np.array([p[2] for p in self.path]),
                "limit_points": limits,
                "limit_loads": np.array([_vertex(s, load, i) for i in limits]),
                "converged": not failed, "series": series}


def _vertex(s, y, i):
    """Extremum of the parabola through the path points i-1, i, i+1 (y against arc length)."""
    if i == 0 or i == len(y) - 1:
        return float(y[i])
    c2, c1, c0 = np.polyfit(s[i - 1:i + 2] - s[i], y[i - 1:i + 2], 2)
    return float(c0 - c1 * c1 / (4 * c2)) if c2 != 0 else float(y[i])


def _tangent(H, F, previous):
    """Unit tangent (du, dlambda) of the path: H du = F dlambda, oriented like ``previous``."""
    n = H.shape[0]
    if previous is None:
        v = spla.spsolve(H.tocsc(), F)
        t = np.append(v, 1.0)
    else:
        # The bordered matrix is regular at limit points where H alone is singular.
        A = sp.bmat([[H, -F[:, None]], [previous[None, :-1], previous[-1:, None]]], format="csc")
        rhs = np.zeros(n + 1)
        rhs[-1] = 1.0
        t = spla.spsolve(A, rhs)
    t /= np.linalg.norm(t)
    if previous is not None and t @ previous < 0:
        t = -t
    return t


def _correct(problem, F, u, lam, u0, lam0, t, h, tol, max_newton):
    """Newton on the bordered system from the predictor; None if it does not converge."""
    for _ in range(max_newton):
        _, g, H = problem.evaluate(u, 2)
        r = g - lam * F
        c = t[:-1] @ (u - u0) + t[-1] * (lam - lam0) - h
        if np.max(np.abs(r)) <= tol and abs(c) <= tol:
            return u, lam, H
        A = sp.bmat([[H, -F[:, None]], [t[None, :-1], t[-1:, None]]], format="csc")
        d = spla.spsolve(A, -np.append(r, c))
        if not np.all(np.isfinite(d)):
            return None
        u, lam = u + d[:-1], lam + d[-1]
    return None


def _lowest(H):
    """Lowest eigenvalue of the reduced Hessian."""
    return float(lowest_modes(H, k=1)[0][0])


# --------------------------------------------------------------------------------------
# the scene's [protocol] type = "continuation"
# --------------------------------------------------------------------------------------

NAME = "continuation"
KEYS = {"nodes": None, "direction": [0.0, 0.0, -1.0], "ds": 0.05, "steps": 200,
        "max_load": None, "max_displacement": None}
SERIES = True


def resolve(t):
    """``nodes`` (required; checked against the lattice in :func:`check`), ``direction``,
    ``ds``, ``steps``, ``max_load``, ``max_displacement``."""
    where = "[protocol]"
    if "nodes" not in t:
        raise SceneError(f"{where} nodes", "missing: the loaded nodes")
    out = {"nodes": t["nodes"],
           "direction": vector(f"{where} direction", t.get("direction", KEYS["direction"]),
                               nonzero=True),
           "ds": positive(f"{where} ds", t.get("ds", KEYS["ds"])),
           "steps": integer(f"{where} steps", t.get("steps", KEYS["steps"]), 1)}
    for key in ("max_load", "max_displacement"):
        out[key] = None if t.get(key) is None else positive(f"{where} {key}", t[key])
    return out


def check(scene, n_nodes):
    """The loaded nodes are nodes of the lattice."""
    p = scene["protocol"]
    p["nodes"] = node_list("[protocol] nodes", p["nodes"], n_nodes)


def work(p, n_nodes):
    """At most ``steps`` points of the path, each state kept (and copied once)."""
    steps = p["steps"]
    return Work(steps=steps, states=2 * (steps + 1), keys="[protocol] steps",
                how=f"{count(steps)} steps of the path", fewer="give fewer steps")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Relax, then trace the path: ``load``, ``displacement``, ``lowest_eigenvalue``,
    ``limit_points``, ``limit_loads``, ``n_steps``. The corrector stops at the scene's
    gradient tolerance (``[solver] gtol`` in units of k a, or ``gtol_abs``)."""
    out, lat, model, x = run_relax(scene, callback)
    p, pvd = scene["protocol"], scene["output"]["pvd"]
    r = continuation(model, x, p["nodes"], p["direction"], constraints=constraints(scene),
                     ds=p["ds"], steps=p["steps"], max_load=p["max_load"],
                     max_displacement=p["max_displacement"],
                     tol=gtol_abs(scene, model),
                     callback=callback, checkpoint=checkpoint)
    out.update(load=r["load"].tolist(), displacement=r["displacement"].tolist(),
               lowest_eigenvalue=r["lowest_eigenvalue"].tolist(),
               limit_points=r["limit_points"].tolist(), limit_loads=r["limit_loads"].tolist(),
               converged=bool(out["converged"] and r["converged"]), n_steps=len(r["load"]))
    series = None
    if pvd is not None:
        f = np.zeros((lat.n_nodes, 3))
        f[p["nodes"]] = p["direction"]
        frames = [{"x": xk, "point_data": {"applied_force": lam * f},
                   "field_data": {"load": float(lam), "arc_length": float(sk)}}
                  for lam, sk, xk in zip(r["load"], r["arc_length"], r["x"])]
        # PVD time: the arc length of the path (monotonic, unlike the load)
        series = {"path": out_dir / pvd, "frames": frames, "reference": r["x"][0],
                  "times": [float(v) for v in r["arc_length"]]}
    return Outcome(out, lat, model, r["x"][-1], series=series)


def summary(scene, result):
    """The shared lines, then the path and its limit loads."""
    limits = ", ".join(f"{v:.6g}" for v in result["limit_loads"]) or "none"
    return [*summary_head(scene, result),
            f"path      {len(result['load'])} points, load from "
            f"{min(result['load']):.4g} to {max(result['load']):.4g}; limit loads: {limits}"]
