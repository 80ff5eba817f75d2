"""A coarser lattice with the same rest metric, and the map from its positions to the fine ones.

:func:`coarsen` keeps a maximal independent set of the nodes (no two kept nodes share an
edge or lie closer than :data:`SPREAD` median edge lengths; every dropped node has a kept
node near it: about a quarter of a triangular lattice),
triangulates them anew, and gives each new edge the rest length the fine springs imply
along it, so that a sheet with a built-in metric (rest lengths grown towards the rim, a
prestrained or non-Euclidean sheet) keeps that metric at the coarse scale. It serves the
multilevel start of Newton (:mod:`springfem.solvers.multilevel`): the coarse sheet finds the
large-scale shape in few, cheap iterations, and the fine one starts from it.

The construction works in the sheet's mean plane (the plane of the two leading principal
axes of its rest positions), so the sheet must be a graph over that plane (a plane, a
disc, a spherical cap less than a hemisphere; not a closed surface):

- the rest metric of each fine triangle is the 2 x 2 tensor ``G`` of the plane with
  ``e.G.e = L0^2`` for its three edge vectors ``e`` and rest lengths ``L0``
  (:func:`springfem.lattices.superlattices.triangle_metric`);
- a new edge's rest length is its 3-D chord times the ratio of two lengths of its segment
  in the plane, measured with the fine triangles' rest metric and with the metric of
  their rest positions (8-point midpoint rule, each point in the fine triangle that holds
  it): a sheet whose rest lengths are its current lengths stays unstrained at every
  level, whatever its curvature;
- fine positions follow from coarse ones by linear (barycentric) interpolation in the
  plane, extrapolated affinely from the nearest coarse triangle outside them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import Delaunay, cKDTree

from springfem.lattices.lattice import MESH_EDGE, Lattice
from springfem.lattices.superlattices import triangle_metric

__all__ = ["Coarsening", "coarsen", "independent_nodes", "mean_plane"]

#: Samples per new edge of the metric integral (midpoint rule).
SAMPLES = 8
#: New triangles of lower quality (1 equilateral, 0 degenerate) are left out: the slivers
#: Delaunay makes along a straight rim.
MIN_QUALITY = 0.1
#: Kept nodes are at least this many median edge lengths apart in the mean plane (below
#: the sqrt(3) of a triangular lattice's second neighbours, so a regular mesh is thinned
#: by its edges alone).
SPREAD = 1.5


@dataclass(frozen=True)
class Coarsening:
    """A coarse lattice and how it sits in the fine one.

    Attributes
    ----------
    lattice : Lattice
        The coarse lattice: nodes at the kept fine nodes' rest positions, new triangles,
        springs along their edges (stiffness: the fine springs' mean at the two ends).
    nodes : ndarray of int, shape (Nc,)
        The fine node of each coarse node.
    prolongation : scipy.sparse.csr_matrix, shape (N, Nc)
        Fine positions ``P @ xc`` (N, 3) from coarse ones (Nc, 3); its rows sum to 1 and it
        reproduces affine maps exactly.
    """

    lattice: Lattice
    nodes: np.ndarray
    prolongation: sp.csr_matrix


def mean_plane(points):
    """Coordinates (N, 2) of points (N, 3) in their mean plane (leading principal axes)."""
    x = np.asarray(points, dtype=float)
    c = x - x.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return c @ vt[:2].T


def independent_nodes(n_nodes, edges, priority):
    """A maximal independent set of a graph, greedy in order of decreasing ``priority``.

    Parameters
    ----------
    n_nodes : int
    edges : ndarray of int, shape (E, 2)
    priority : ndarray, shape (N,)
        Distinct values; a node joins the set when it outranks every undecided neighbour
        (the set is the one the sequential greedy algorithm would take in this order).

    Returns
    -------
    ndarray of int
        The nodes of the set, sorted.
    """
    e = np.asarray(edges, dtype=np.int64)
    adj = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])),
                        shape=(n_nodes, n_nodes)).tocsr()
    rows = np.repeat(np.arange(n_nodes), np.diff(adj.indptr))
    state = np.zeros(n_nodes, dtype=np.int8)  # 0 undecided, 1 in, -1 out
    while np.any(state == 0):
        p = np.where(state == 0, priority, -np.inf)
        best = np.full(n_nodes, -np.inf)
        np.maximum.at(best, rows, p[adj.indices])
        pick = (state == 0) & (p > best)
        state[pick] = 1
        state[(state == 0) & (adj @ pick.astype(float) > 0)] = -1
    return np.flatnonzero(state == 1)


def coarsen(lattice):
    """A coarser lattice with the rest metric of ``lattice``, and its prolongation.

    Parameters
    ----------
    lattice : Lattice
        A sheet that is a graph over its mean plane. Only its mesh-edge springs
        (``spring_kind == 0``) enter the metric; extra edge springs have no coarse
        counterpart.

    Returns
    -------
    Coarsening

    Raises
    ------
    ValueError
        If the sheet folds over its mean plane (its triangles there do not all have the
        same orientation), or if too few nodes are left to triangulate.

    Examples
    --------
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(9, 9)
    >>> c = coarsen(lat)
    >>> c.lattice.n_nodes < lat.n_nodes / 2, c.prolongation.shape == (81, c.lattice.n_nodes)
    (True, True)
    """
    X, tri, n = lattice.points, lattice.triangles, lattice.n_nodes
    Y = mean_plane(X)
    ev = np.stack([Y[tri[:, j]] - Y[tri[:, i]] for i, j in ((1, 2), (2, 0), (0, 1))], axis=1)
    signed = ev[:, 0, 0] * ev[:, 1, 1] - ev[:, 0, 1] * ev[:, 1, 0]
    if not (np.all(signed > 0) or np.all(signed < 0)):
        raise ValueError("the sheet folds over its mean plane: coarsening needs a sheet that "
                         "is a graph over a plane (a plane, a disc, a cap smaller than a "
                         "hemisphere)")
    mesh = lattice.spring_kind == MESH_EDGE
    springs, rest, k = lattice.springs[mesh], lattice.rest_length[mesh], lattice.stiffness[mesh]
    # independent in the mesh and at least SPREAD median edges apart in the plane, so
    # that crowded regions (the centre of a polar mesh) thin out as much as the rest
    h = SPREAD * float(np.median(np.linalg.norm(Y[springs[:, 1]] - Y[springs[:, 0]], axis=1)))
    near = cKDTree(Y).query_pairs(h, output_type="ndarray")
    keep = independent_nodes(n, np.concatenate([springs, near]), _priority(lattice, Y))
    if len(keep) < 3:
        raise ValueError(f"only {len(keep)} nodes would be left: the sheet is too small to "
                         "coarsen")
    ct, keep = _triangulate(Y, keep, lattice, np.sign(signed[0]))
    fields = _triangle_metrics(Y, X, tri, springs, rest, n)
    ce = np.unique(np.sort(np.concatenate([ct[:, [0, 1]], ct[:, [1, 2]], ct[:, [2, 0]]]),
                           axis=1), axis=0)
    chord = np.linalg.norm(X[keep[ce[:, 1]]] - X[keep[ce[:, 0]]], axis=1)
    rest_c = chord * _metric_ratio(Y, tri, fields, keep[ce[:, 0]], keep[ce[:, 1]])
    k_node = _node_mean(springs, k, n)
    k_c = 0.5 * (k_node[keep[ce[:, 0]]] + k_node[keep[ce[:, 1]]])
    coarse = Lattice(X[keep], ct, ce, rest_c, k_c, a=float(np.median(chord)))
    return Coarsening(coarse, keep, _prolongation(Y, keep, ct))


def _priority(lattice, Y):
    """Corners first, then the rest of the boundary, then a sweep row by row: on a regular
    mesh the greedy set is then a regular sublattice."""
    n = lattice.n_nodes
    rim = lattice.boundary_nodes()
    corner = rim & (np.bincount(lattice.triangles.ravel(), minlength=n) <= 2)
    order = np.lexsort((Y[:, 0], np.round(Y[:, 1] / (0.3 * lattice.a))))
    sweep = np.empty(n)
    sweep[order] = 1.0 - np.arange(n) / n
    return sweep + rim + 2.0 * corner


def _triangulate(Y, keep, lattice, orientation):
    """Delaunay triangles of the kept nodes inside the sheet, oriented as the fine ones;
    ``keep`` without the nodes no triangle uses."""
    d = Delaunay(Y[keep]).simplices
    inside = cKDTree(Y).query(Y[keep][d].mean(axis=1))[0] < 0.75 * lattice.a
    p = Y[keep][d]
    e1, e2, e3 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0], p[:, 2] - p[:, 1]
    signed = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    # slivers along a straight rim (its collinear nodes): quality 2 sqrt(3) |A| / sum l^2
    quality = 2 * np.sqrt(3) * np.abs(signed) / np.sum(e1 ** 2 + e2 ** 2 + e3 ** 2, axis=1)
    ok = inside & (quality > MIN_QUALITY)
    d, signed = d[ok], signed[ok]
    flip = np.sign(signed) != orientation
    d[flip] = d[flip][:, [0, 2, 1]]
    used = np.unique(d)
    renumber = np.full(len(keep), -1)
    renumber[used] = np.arange(len(used))
    return renumber[d], keep[used]


def _node_mean(springs, values, n):
    """Mean of spring values over the springs at each node (1 where a node has none)."""
    total = np.bincount(springs.ravel(), np.repeat(values, 2), minlength=n)
    count = np.bincount(springs.ravel(), minlength=n)
    return np.where(count > 0, total / np.maximum(count, 1), 1.0)


def _triangle_metrics(Y, X, tri, springs, rest, n):
    """Per fine triangle (T, 3): the rest metric and the metric of the rest positions,
    components (G11, G12, G22) in the mean plane."""
    key = np.sort(springs, axis=1) @ np.array([n, 1])
    order = np.argsort(key)
    pairs = ((1, 2), (2, 0), (0, 1))
    edge_key = [np.sort(tri[:, [i, j]], axis=1) @ np.array([n, 1]) for i, j in pairs]
    L0 = np.stack([rest[order[np.searchsorted(key[order], kk)]] for kk in edge_key], axis=1)
    Lx = np.stack([np.linalg.norm(X[tri[:, j]] - X[tri[:, i]], axis=1) for i, j in pairs], 1)
    ev = np.stack([Y[tri[:, j]] - Y[tri[:, i]] for i, j in pairs], axis=1)
    out = []
    for L in (L0, Lx):
        G = triangle_metric(ev, L)
        out.append(np.stack([G[:, 0, 0], G[:, 0, 1], G[:, 1, 1]], axis=1))
    return out


def _metric_ratio(Y, tri, fields, a, b):
    """Length of each segment Y[a] -> Y[b] in the fine triangles' rest metric over its
    length in the metric of their rest positions (midpoint rule, :data:`SAMPLES` points)."""
    t = (np.arange(SAMPLES) + 0.5) / SAMPLES
    d = Y[b] - Y[a]
    s = (Y[a][:, None, :] + t[None, :, None] * d[:, None, :]).reshape(-1, 2)
    where, _ = _locate(Y, tri, s)  # on the rim, outside by round-off: the nearest triangle
    dd = np.repeat(d / SAMPLES, SAMPLES, axis=0)
    lengths = []
    for F in fields:
        f = F[where]
        q = f[:, 0] * dd[:, 0] ** 2 + 2 * f[:, 1] * dd[:, 0] * dd[:, 1] + f[:, 2] * dd[:, 1] ** 2
        lengths.append(np.sqrt(np.maximum(q, 0.0)).reshape(-1, SAMPLES).sum(axis=1))
    return lengths[0] / lengths[1]


def _prolongation(Y, keep, ct):
    """Barycentric weights (N, Nc) of every fine node in its coarse triangle; outside every
    triangle, those of the nearest triangle (by centroid), extrapolated."""
    which, w = _locate(Y[keep], ct, Y)
    n = len(Y)
    return sp.csr_matrix((w.ravel(), (np.repeat(np.arange(n), 3), ct[which].ravel())),
                         shape=(n, len(keep)))


def _locate(Yc, ct, points):
    """The triangle of ``ct`` holding each point, and the point's barycentric weights (n, 3)
    in it; for a point in none of the few triangles nearest by centroid, the nearest one
    and its extrapolated weights."""
    cen = Yc[ct].mean(axis=1)
    _, cand = cKDTree(cen).query(points, k=min(8, len(ct)))
    cand = cand.reshape(len(points), -1)
    A = Yc[ct[cand]]  # (n, k, 3, 2)
    M = np.stack([A[..., 0, :] - A[..., 2, :], A[..., 1, :] - A[..., 2, :]], axis=-1)
    l12 = np.linalg.solve(M, (points[:, None, :] - A[..., 2, :])[..., None])[..., 0]
    w = np.concatenate([l12, 1.0 - l12.sum(axis=-1, keepdims=True)], axis=-1)
    ok = w.min(axis=-1) >= -1e-9
    pick = np.where(ok.any(axis=1), np.argmax(ok, axis=1), 0)  # candidate 0: the nearest
    rows = np.arange(len(points))
    return cand[rows, pick], w[rows, pick]
