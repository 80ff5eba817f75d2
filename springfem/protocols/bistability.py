"""Bistability survey: which nodes of a relaxed sheet have a second, mirrored stable state.

See docs/model.md. For every interior node (six neighbours): fit a plane to its six
neighbours and mirror the node through it; holding all other nodes fixed, find the nearby
stationary point of the energy in that node's three coordinates by Newton's method. If it
lands within ``flip_tol * a`` of the original position, retry from the mirror point plus a
seeded random displacement of up to ``kick * a``, up to ``trials`` times. If a distinct point is
found, relax the whole sheet from there; the node is bistable if it still ends more than
``flip_tol * a`` from where it started.

Choices made here (the survey's definition leaves them open):

- *Local Newton.* The node's 3-vector of the gradient and 3 x 3 diagonal block of the
  Hessian come from :meth:`springfem.Model.evaluate` on the whole sheet. The step is
  ``-H^-1 g`` through the eigen-decomposition of the block (eigenvalues floored in magnitude
  at ``1e-10`` of the largest, so a singular block gives a pseudo-inverse step, not a crash),
  capped at ``0.25 a`` (the damping). Converged when the node's gradient max-norm is
  ``<= 1e-9 k a`` (or the step is below ``1e-12 a``); at most 50 iterations. Only converged
  points count as "found". Newton finds any stationary point, minimum or saddle; whether it
  is a local minimum is reported (``local_minimum``) but the whole-sheet relaxation decides.
- *Vectorisation.* Nodes that share no element (spring, hinge, ...) have independent
  energies in their own coordinates, so a whole set of them is moved and Newton-iterated at
  once with one evaluation per iteration; this is exactly equivalent to one node at a time.
  The sets come from a greedy colouring of the surveyed nodes in index order.
- *Randomness.* Node ``i`` draws its kicks from ``np.random.default_rng([seed, i])``,
  uniform in the ball of radius ``kick * a``: results do not depend on which other nodes
  are surveyed or on the colouring.
- *Where the node ends.* The relaxed sheet is a free body that may drift or turn a little,
  so the node's end position is read in the frame of its six neighbours: the relaxed ring is
  aligned onto the original ring (Kabsch, proper rotation) and the same motion is applied to
  the node. ``other_position`` is that aligned position, i.e. in the frame of ``x``.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from springfem.analysis import geometry
from springfem.progress import stage
from springfem.protocols.base import Outcome, relax_options, run_relax, sum_counts, summary_head
from springfem.protocols.checks import SceneError, integer, positive
from springfem.protocols.work import Work, count
from springfem.solvers.relaxation import relax

__all__ = ["survey", "flip", "interior_rings", "mirror_node", "rim_height", "local_newton"]

_NEWTON_GTOL = 1e-9  # local gradient max-norm, units of k a
_NEWTON_XTOL = 1e-12  # step length, units of a
_NEWTON_MAXITER = 50
_MAX_STEP = 0.25  # Newton step cap (damping), units of a


def interior_rings(lattice):
    """The six mesh neighbours of every interior node, in angular order.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice

    Returns
    -------
    rings : ndarray of int64, shape (N, 6)
        Row ``i`` lists the six neighbours of node ``i`` sorted by angle around it in the
        lattice's reference points; -1 for nodes that are not interior (on the boundary or
        without exactly six neighbours).

    Examples
    --------
    >>> import springfem
    >>> rings = interior_rings(springfem.lattices.equilateral(3, 3))
    >>> int((rings[:, 0] >= 0).sum()), sorted(rings[4].tolist())
    (1, [1, 2, 3, 5, 7, 8])
    """
    n = lattice.n_nodes
    edges = lattice.edges()
    pairs = np.concatenate([edges, edges[:, ::-1]])
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    count = np.bincount(pairs[:, 0], minlength=n)
    ok = (count == 6) & ~lattice.boundary_nodes()
    rings = np.full((n, 6), -1, dtype=np.int64)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    idx = np.flatnonzero(ok)
    if len(idx):
        nb = pairs[start[idx][:, None] + np.arange(6), 1]
        d = lattice.points[nb] - lattice.points[idx][:, None, :]
        order = np.argsort(np.arctan2(d[..., 1], d[..., 0]), axis=1, kind="stable")
        rings[idx] = np.take_along_axis(nb, order, axis=1)
    return rings


def mirror_node(x, lattice, nodes):
    """Images of nodes mirrored through the least-squares planes of their six neighbours.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions (units of length).
    lattice : springfem.lattices.Lattice
    nodes : array_like of int, shape (m,)
        Interior nodes to mirror.

    Returns
    -------
    mirrored : ndarray, shape (m, 3)
        The mirror images (units of length); the other nodes are not moved.

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(3, 3)
    >>> x = lat.points.copy(); x[4, 2] = 0.3
    >>> mirror_node(x, lat, [4]).round(12).tolist()
    [[1.5, 0.866025403784, -0.3]]
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    rings = interior_rings(lattice)
    nodes = np.asarray(nodes, dtype=np.int64).ravel()
    _nodes(rings, nodes)
    return _mirror(x, nodes, rings[nodes])


def _plane(x, ring):
    """Centroid (m, 3) and unit normal (m, 3) of the planes fitted to the rings (m, 6)."""
    out_c, out_n = [], []
    for r in np.atleast_2d(ring):
        c, nrm, _ = geometry.fit_midplane(x[r])
        out_c.append(c)
        out_n.append(nrm)
    return np.array(out_c).reshape(-1, 3), np.array(out_n).reshape(-1, 3)


def _mirror(x, nodes, rings):
    """Images (m, 3) of ``x[nodes]`` through the planes fitted to ``rings`` (m, 6)."""
    c, nrm = _plane(x, rings)
    h = np.einsum("mi,mi->m", x[nodes] - c, nrm)
    return x[nodes] - 2.0 * h[:, None] * nrm


def rim_height(x, lattice, nodes=None, frame=None):
    """Signed height of nodes above the plane fitted to their six neighbours.

    Parameters
    ----------
    x : ndarray, shape (N, 3)
        Node positions (units of length); the heights of ``x[nodes]`` are measured.
    lattice : springfem.lattices.Lattice
    nodes : array_like of int, optional
        Interior nodes (default: all interior nodes).
    frame : ndarray, shape (N, 3), optional
        Positions whose rings define the planes (default ``x``); use the original sheet to
        measure an other state's node position in the original rim plane.

    Returns
    -------
    h : ndarray, shape (N,)
        Height along the plane normal oriented to +z (see
        :func:`springfem.analysis.geometry.fit_midplane`), units of length; NaN where not measured.
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    frame = x if frame is None else np.asarray(frame, dtype=float).reshape(-1, 3)
    rings = interior_rings(lattice)
    nodes = _nodes(rings, nodes)
    c, nrm = _plane(frame, rings[nodes])
    h = np.full(len(x), np.nan)
    h[nodes] = np.einsum("mi,mi->m", x[nodes] - c, nrm)
    return h


def _nodes(rings, nodes):
    """Sorted unique surveyed nodes; ValueError for non-interior ones."""
    interior = np.flatnonzero(rings[:, 0] >= 0)
    if nodes is None:
        return interior
    nodes = np.unique(np.asarray(nodes, dtype=np.int64).ravel())
    bad = nodes[(nodes < 0) | (nodes >= len(rings))]
    if len(bad) == 0:
        bad = nodes[rings[nodes, 0] < 0]
    if len(bad):
        raise ValueError(f"nodes {bad[:10].tolist()} are not interior nodes (six neighbours)")
    return nodes


def _independent_sets(model, nodes):
    """Greedy colouring of ``nodes``: lists of nodes that share no element of the model."""
    n = model.n_nodes
    rows, cols = [], []
    for term in model.terms:
        e = term.nodes
        for p in range(e.shape[1]):
            for q in range(e.shape[1]):
                if p != q:
                    rows.append(e[:, p])
                    cols.append(e[:, q])
    if rows:
        r, c = np.concatenate(rows), np.concatenate(cols)
        adj = sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, n))
    else:
        adj = sp.csr_matrix((n, n))
    colour = np.full(n, -1)
    for i in nodes:
        taken = set(colour[adj.indices[adj.indptr[i]:adj.indptr[i + 1]]].tolist())
        colour[i] = next(k for k in range(len(nodes) + 1) if k not in taken)
    return [nodes[colour[nodes] == k] for k in range(colour.max() + 1)] if len(nodes) else []


class _NodeEnergy:
    """Gradient and 3 x 3 Hessian block of the energy in the coordinates of single nodes.

    Only the elements that touch the nodes are evaluated (through each term's kernel), so
    one call costs a few dozen elements instead of the whole sheet; the numbers equal the
    node's rows of :meth:`springfem.Model.evaluate` (the tests check this). The nodes must
    share no element (:func:`_independent_sets`): then every element holds at most one.
    """

    def __init__(self, model, nodes):
        self.nodes = np.asarray(nodes, dtype=np.int64)
        where = np.full(model.n_nodes, -1)
        where[self.nodes] = np.arange(len(self.nodes))
        self.parts = []
        for term in model.terms:
            slot = where[term.nodes]  # (n_elem, m): group index or -1
            elem, p = np.nonzero(slot >= 0)
            if len(elem):
                self.parts.append((term, elem, p, slot[elem, p]))

    def __call__(self, x):
        """Gradients (m, 3) and Hessian blocks (m, 3, 3) of the nodes at positions ``x``."""
        m = len(self.nodes)
        g = np.zeros((m, 3))
        H = np.zeros((m, 3, 3))
        for term, elem, p, k in self.parts:
            _, ge, He = term.call(x, elem, 2)
            cols = 3 * p[:, None] + np.arange(3)
            r = np.arange(len(elem))[:, None]
            np.add.at(g, k, ge[r, cols])
            if He is not None:
                np.add.at(H, k, He[r[:, :, None], cols[:, :, None], cols[:, None, :]])
        return g, H


def _newton_step(g, H, a):
    """Damped Newton steps (m, 3) for gradients (m, 3) and symmetric blocks (m, 3, 3)."""
    lam, V = np.linalg.eigh(0.5 * (H + np.swapaxes(H, 1, 2)))
    floor = 1e-10 * np.maximum(np.abs(lam).max(axis=1, keepdims=True), 1e-300)
    lam = np.where(np.abs(lam) < floor, np.where(lam < 0, -floor, floor), lam)
    dx = -np.einsum("mij,mj->mi", V, np.einsum("mji,mj->mi", V, g) / lam)
    norm = np.linalg.norm(dx, axis=1, keepdims=True)
    return dx * np.minimum(1.0, _MAX_STEP * a / np.maximum(norm, 1e-300))


def local_newton(model, x, nodes, starts):
    """Stationary points of the energy in each node's coordinates, all other nodes held.

    Parameters
    ----------
    model : springfem.Model
    x : ndarray, shape (N, 3)
        Positions of the held nodes (units of length).
    nodes : ndarray of int, shape (m,)
        Nodes that share no element of the model (their problems are independent).
    starts : ndarray, shape (m, 3)
        Start positions of the nodes.

    Returns
    -------
    p : ndarray, shape (m, 3)
        End positions (units of length).
    converged : ndarray of bool, shape (m,)
        Gradient max-norm ``<= 1e-9 k a`` (or step below ``1e-12 a``) within 50 iterations.
    minimum : ndarray of bool, shape (m,)
        The node's 3 x 3 Hessian block is positive definite at ``p``.
    """
    a = model.lattice.a
    nodes = np.asarray(nodes, dtype=np.int64)
    local = _NodeEnergy(model, nodes)
    p = np.array(starts, dtype=float).reshape(-1, 3)
    done = np.zeros(len(nodes), dtype=bool)
    xt = np.array(x, dtype=float)
    for _ in range(_NEWTON_MAXITER + 1):
        xt[nodes] = p
        g, H = local(xt)
        done |= np.abs(g).max(axis=1) <= _NEWTON_GTOL
        if done.all():
            break
        dx = _newton_step(g, H, a)
        dx[done] = 0.0
        p += dx
        done |= np.linalg.norm(dx, axis=1) <= _NEWTON_XTOL * a
    xt[nodes] = p
    g, H = local(xt)
    minimum = np.linalg.eigvalsh(0.5 * (H + np.swapaxes(H, 1, 2)))[:, 0] > 0
    return p, done, minimum


def _kicks(seed, node, trials, kick, a):
    """Seeded displacements (trials, 3), uniform in the ball of radius ``kick * a``."""
    rng = np.random.default_rng([int(seed), int(node)])
    d = rng.standard_normal((trials, 3))
    r = kick * a * rng.uniform(0.0, 1.0, trials) ** (1.0 / 3.0)
    return d / np.linalg.norm(d, axis=1, keepdims=True) * r[:, None]


def _find_other(model, x, nodes, rings, tol, kick, trials, seed):
    """Local Newton from the mirror point, then kicked retries; per-node results."""
    a = model.lattice.a
    mirror = _mirror(x, nodes, rings[nodes])
    kicks = np.stack([_kicks(seed, i, trials, kick, a) for i in nodes]) if len(nodes) else None
    found = np.zeros(len(nodes), dtype=bool)
    point = np.full((len(nodes), 3), np.nan)
    is_min = np.zeros(len(nodes), dtype=bool)
    used = np.zeros(len(nodes), dtype=np.int64)
    for t in range(trials + 1):
        act = np.flatnonzero(~found)
        if len(act) == 0:
            break
        start = mirror[act] + (kicks[act, t - 1] if t > 0 else 0.0)
        p, conv, mini = local_newton(model, x, nodes[act], start)
        used[act] = t
        hit = conv & (np.linalg.norm(p - x[nodes[act]], axis=1) > tol * a)
        found[act[hit]] = True
        point[act[hit]] = p[hit]
        is_min[act[hit]] = mini[hit]
    return found, point, is_min, used


def _end_position(x, y, node, ring):
    """Node ``node`` of ``y`` moved by the rigid motion taking ``y[ring]`` onto ``x[ring]``."""
    R, t, _ = geometry.kabsch(y[ring], x[ring])
    return R @ y[node] + t


def _relax_trials(model, x, rings, nodes, starts, opts, bar=None):
    """Relax the whole sheet from each node moved to its start; (end, energy, converged,
    counts) each, ``counts`` those of :func:`springfem.solvers.result.sum_counts`.

    ``end`` is the node's ring-aligned end position (:func:`_end_position`). One task of
    :func:`survey` on an executor. ``bar``, a :class:`springfem.progress.Stage`, counts
    the relaxations done.
    """
    out = []
    for i, p in zip(nodes, starts):
        start = x.copy()
        start[i] = p
        res = relax(model, start, **opts)
        out.append((_end_position(x, res.x, i, rings[i]), float(res.energy), bool(res.converged),
                    sum_counts(res)))
        if bar is not None:
            bar.update()
    return out


def survey(model, x, nodes=None, *, flip_tol=0.05, kick=0.3, trials=30, seed=0, method="flow",
           callback=None, executor=None, progress=None, **relax_options):
    """Survey interior nodes for a second stable state (docs/model.md).

    Parameters
    ----------
    model : springfem.Model
    x : array_like, shape (N, 3) or (3N,)
        A relaxed state of the sheet (units of length). Distances are measured from it, so
        it should be a minimum: an unrelaxed start would move in every relaxation.
    nodes : array_like of int, optional
        Interior nodes (six neighbours) to survey; default all interior nodes.
    flip_tol : float
        Distinctness threshold, units of the lattice spacing ``a`` (the study's: 0.05).
    kick : float
        Radius of the random retry displacements, units of ``a`` (the study's: 0.3).
    trials : int
        Retries after the plain mirror start (the study's: 30).
    seed : int
        Seed of the retries; node ``i`` uses ``np.random.default_rng([seed, i])``.
    method : str
        Minimiser of the whole-sheet relaxations (default the physical gradient flow).
    callback : callable, optional
        Passed to every whole-sheet relaxation, e.g. a
        :class:`springfem.runs.progress.Progress` (serial runs only).
    executor : concurrent.futures.Executor, optional
        Runs the whole-sheet relaxations (the costly part), one task per batch of nodes,
        e.g. a :class:`springfem.runs.executor.DaskExecutor`; its ``map`` must return results in
        input order. Default: serially here. The results are the same either way.
    progress : None, bool or file-like
        A bar named ``bistability`` over the whole-sheet relaxations (one per node with a
        second stationary point), with ETA (:mod:`springfem.progress`). None (default): as
        the code around it, off unless turned on; True: on ``sys.stderr``; a stream: there.
    **relax_options
        Passed to :func:`springfem.relax` (backend, gtol, maxiter, the flow's ``tol``, ...).

    Returns
    -------
    dict
        Arrays over all N nodes (non-surveyed nodes: False / NaN / -1):

        - ``bistable`` (N,) bool: a second state survives the whole-sheet relaxation.
        - ``other_energy`` (N,): energy of the relaxed other state (units of k a^2), NaN if
          there is none; ``energy`` (float) is the energy of ``x``.
        - ``other_position`` (N, 3): the node's position in the other state, in the frame of
          ``x`` (ring-aligned, see the module notes); NaN if none.
        - ``angular_deficit`` (N,): ``2 pi`` minus the node's triangle angles in ``x`` (rad),
          NaN on the boundary.
        - ``surveyed`` (N,) bool.
        - ``local_found`` (N,) bool, ``local_position`` (N, 3), ``local_minimum`` (N,) bool:
          the distinct stationary point of the one-node problem and whether it is a minimum
          there; ``trials_used`` (N,) int (0: the mirror start itself was distinct).
        - ``displacement`` (N,): the node's ring-aligned distance from ``x`` after the
          whole-sheet relaxation (units of length), NaN if none was run;
          ``relax_converged`` (N,) bool.
        - ``n_surveyed``, ``n_found``, ``n_bistable`` (int), ``nodes`` (surveyed, sorted).
        - ``counts``: the whole-sheet relaxations' ``nit``, ``nfev``, ... summed
          (:func:`springfem.solvers.result.sum_counts`).

    Examples
    --------
    >>> import springfem
    >>> from springfem.solvers.starts import relaxed_flat
    >>> lat, model, res = relaxed_flat(springfem.lattices.puckered(5, 5), bending=None)
    >>> out = survey(model, res.x)
    >>> apex = lat.point_data["apex"]
    >>> bool(out["bistable"][apex].all()), out["n_surveyed"]
    (True, 9)
    """
    for name, v in (("flip_tol", flip_tol), ("kick", kick)):
        if not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be finite and >= 0, got {v!r}")
    if int(trials) != trials or trials < 0:
        raise ValueError(f"trials must be a non-negative integer, got {trials!r}")
    trials = int(trials)
    a = model.lattice.a
    x = model._x(x).copy()
    rings = interior_rings(model.lattice)
    nodes = _nodes(rings, nodes)
    n = model.n_nodes
    out = {
        "bistable": np.zeros(n, dtype=bool), "other_energy": np.full(n, np.nan),
        "other_position": np.full((n, 3), np.nan), "surveyed": np.zeros(n, dtype=bool),
        "local_found": np.zeros(n, dtype=bool), "local_position": np.full((n, 3), np.nan),
        "local_minimum": np.zeros(n, dtype=bool), "trials_used": np.full(n, -1),
        "displacement": np.full(n, np.nan), "relax_converged": np.zeros(n, dtype=bool),
    }
    out["surveyed"][nodes] = True
    for group in _independent_sets(model, nodes):
        found, point, is_min, used = _find_other(model, x, group, rings, flip_tol, kick, trials,
                                                 seed)
        out["local_found"][group] = found
        out["local_position"][group] = point
        out["local_minimum"][group] = is_min
        out["trials_used"][group] = used
    found = np.flatnonzero(out["local_found"])
    starts = out["local_position"][found]
    with stage("bistability", total=len(found), progress=progress, unit="node") as bar:
        if executor is None:
            ends = _relax_trials(model, x, rings, found, starts,
                                 dict(relax_options, method=method, callback=callback), bar)
        else:
            n = getattr(executor, "n_workers", None) or 8
            parts = (np.array_split(np.arange(len(found)), min(len(found), 4 * n))
                     if len(found) else [])
            run = functools.partial(_relax_trials, model, x, rings,
                                    opts=dict(relax_options, method=method))
            ends = []
            for batch in executor.map(run, [found[p] for p in parts],
                                      [starts[p] for p in parts]):
                ends += batch
                bar.update(len(batch))
    for i, (end, energy, converged, _) in zip(found, ends):
        d = float(np.linalg.norm(end - x[i]))
        out["displacement"][i] = d
        out["relax_converged"][i] = converged
        if d > flip_tol * a:
            out["bistable"][i] = True
            out["other_energy"][i] = energy
            out["other_position"][i] = end
    out["angular_deficit"] = geometry.angular_deficit(x, model.lattice.triangles)[0]
    out.update(energy=float(model.energy(x)), nodes=nodes, n_surveyed=len(nodes),
               n_found=int(out["local_found"].sum()), n_bistable=int(out["bistable"].sum()),
               counts=sum_counts(*(t[3] for t in ends)))
    return out


def flip(model, x, node, *, flip_tol=0.05, method="flow", n_top=5, callback=None,
         **relax_options):
    """Flip one node (mirror it through its rim plane), relax the sheet, report what changed.

    Parameters
    ----------
    model : springfem.Model
    x : array_like, shape (N, 3) or (3N,)
        A relaxed state (units of length).
    node : int
        Interior node to flip, usually an apex.
    flip_tol : float
        The node counts as flipped if it ends more than ``flip_tol * a`` from its start
        (ring-aligned, as in :func:`survey`).
    method : str
        Minimiser of the relaxation (default the gradient flow).
    n_top : int
        How many of the most-moved nodes to list.
    callback : callable, optional
        Passed to the relaxation (:func:`springfem.relax`).
    **relax_options
        Passed to :func:`springfem.relax`.

    Returns
    -------
    dict
        - ``x`` (N, 3): the relaxed flipped sheet, Kabsch-aligned onto ``x`` (all nodes).
        - ``flipped`` (bool), ``node_displacement`` (float, units of length, ring-aligned).
        - ``energy_before``, ``energy_after`` (units of k a^2), ``converged``, ``counts``
          (the relaxation's ``nit``, ``nfev``, ...: :func:`springfem.solvers.result.sum_counts`).
        - ``displacement`` (N,): per-node distance between the aligned result and ``x``
          (units of length); ``rmsd`` after alignment; ``moved_most``: the ``n_top`` node
          indices of largest displacement, largest first.
        - ``deficit_before``, ``deficit_after`` (N,) (rad, NaN on the boundary),
          ``total_deficit_before``, ``total_deficit_after``, ``total_deficit_change``: sums
          over interior nodes (rad).
        - ``mean_curvature_before``, ``mean_curvature_after``, ``mean_curvature_change``
          (N,) (units of 1 / length, NaN on the boundary), ``mean_curvature_change_total``:
          sum of ``|change|`` over interior nodes, ``mean_curvature_change_rms``.
    """
    x = model._x(x).copy()
    rings = interior_rings(model.lattice)
    node = int(_nodes(rings, [node])[0])
    tri = model.lattice.triangles
    start = x.copy()
    start[node] = _mirror(x, np.array([node]), rings[[node]])[0]
    res = relax(model, start, **dict(relax_options, method=method, callback=callback))
    R, t, rmsd = geometry.kabsch(res.x, x)
    y = res.x @ R.T + t
    disp = np.linalg.norm(y - x, axis=1)
    d_node = float(np.linalg.norm(_end_position(x, res.x, node, rings[node]) - x[node]))
    k0, k1 = (geometry.angular_deficit(p, tri)[0] for p in (x, y))
    h0, h1 = (geometry.mean_curvature(p, tri) for p in (x, y))
    dh = h1 - h0
    return {
        "x": y, "flipped": d_node > flip_tol * model.lattice.a, "node_displacement": d_node,
        "energy_before": float(model.energy(x)), "energy_after": float(res.energy),
        "converged": bool(res.converged), "counts": sum_counts(res), "displacement": disp,
        "rmsd": float(rmsd),
        "moved_most": np.argsort(-disp, kind="stable")[:n_top],
        "deficit_before": k0, "deficit_after": k1, "total_deficit_before": float(np.nansum(k0)),
        "total_deficit_after": float(np.nansum(k1)),
        "total_deficit_change": float(np.nansum(k1) - np.nansum(k0)),
        "mean_curvature_before": h0, "mean_curvature_after": h1, "mean_curvature_change": dh,
        "mean_curvature_change_total": float(np.nansum(np.abs(dh))),
        "mean_curvature_change_rms": float(np.sqrt(np.nanmean(dh**2))),
    }


# --------------------------------------------------------------------------------------
# the scene's [protocol] type = "bistability"
# --------------------------------------------------------------------------------------

NAME = "bistability"
KEYS = {"flip_tol": 0.05, "kick": 0.3, "trials": 30, "seed": 0}
METHOD = "flow"  # which minimum is found matters: the flow unless [solver] method says
RENAMED = {"tol": "renamed: the flip threshold is [protocol] flip_tol ([solver] tol is the "
                  "flow's step-error tolerance)"}


def resolve(t):
    """``flip_tol``, ``kick``, ``trials`` and ``seed`` of :func:`survey`."""
    where = "[protocol]"
    return {"flip_tol": positive(f"{where} flip_tol", t.get("flip_tol", KEYS["flip_tol"])),
            "kick": positive(f"{where} kick", t.get("kick", KEYS["kick"])),
            "trials": integer(f"{where} trials", t.get("trials", KEYS["trials"]), 1),
            "seed": integer(f"{where} seed", t.get("seed", KEYS["seed"]), 0)}


def check(scene, n_nodes):
    """The protocol sets its own constraints."""
    if any(scene["constraints"].values()):
        raise SceneError("[constraints]", f"protocol {NAME!r} sets its own constraints")


def work(p, n_nodes):
    """Up to ``trials + 1`` kicks of every (interior) node, a whole-sheet relaxation of each
    node that has a second state; a few arrays over the nodes."""
    steps = (p["trials"] + 1) * n_nodes
    return Work(steps=steps, states=8, keys="[protocol] trials",
                how=f"(trials + 1) x {n_nodes} nodes = {count(steps)} kicks",
                fewer="give fewer trials")


def run(scene, callback=None, out_dir=None, checkpoint=None):
    """Relax, then survey every interior node: ``n_surveyed``, ``n_bistable``,
    ``bistable_nodes`` (``nit``, ``nfev`` and the other counts: every relaxation); the VTU carries
    ``bistable``, ``angular_deficit`` and ``other_energy``. Every relaxation takes the
    scene's ``[solver]`` table."""
    out, lat, model, x = run_relax(scene, callback)
    p = scene["protocol"]
    opts = relax_options(scene)
    r = survey(model, x, flip_tol=p["flip_tol"], kick=p["kick"], trials=p["trials"],
               seed=p["seed"], callback=callback, **opts)
    out.update(**sum_counts(out, r["counts"]), n_surveyed=int(r["n_surveyed"]),
               n_bistable=int(r["n_bistable"]),
               bistable_nodes=np.flatnonzero(r["bistable"]).tolist())
    point_data = {"bistable": r["bistable"].astype(float), "angular_deficit": r["angular_deficit"],
                  "other_energy": r["other_energy"]}
    return Outcome(out, lat, model, x, point_data)


def summary(scene, result):
    """The shared lines, then the bistable nodes."""
    return [*summary_head(scene, result),
            f"bistable  {result['n_bistable']} of {result['n_surveyed']} interior nodes: "
            f"{result['bistable_nodes']}"]
