"""Mesh topology of a triangle list: the half-edge table and the boundary of a sheet.

Everything here depends only on the triangles ``(T, 3)`` and the node count ``N``, never on
positions or springs. :func:`boundary_nodes` is the one boundary routine of springfem
(:meth:`springfem.lattices.Lattice.boundary_nodes` and :mod:`springfem.analysis.geometry` use it).
"""

from __future__ import annotations

import numpy as np

__all__ = ["boundary_nodes"]


def _readonly(arr):
    """Mark an array read-only and return it."""
    arr.setflags(write=False)
    return arr


def _edge_keys(pairs, n_nodes):
    """Scalar key min * N + max of node pairs (int64; fine for N up to 3e9)."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1])
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    return lo * np.int64(n_nodes) + hi


class _Topology:
    """Half-edges of a triangle list, grouped by undirected edge (built once, shared).

    Half-edge ``h = 3 t + k`` of triangle ``t = (v0, v1, v2)`` runs from ``v_k`` to
    ``v_(k+1) mod 3``; its opposite vertex is ``v_(k+2) mod 3``.

    Attributes
    ----------
    edges : (E, 2) int64, unique edges (lo, hi), sorted lexicographically.
    count : (E,) number of triangles on each edge.
    he_first : (E,) first half-edge of each edge (in sorted order), ``he_second`` the next
        one (-1 where ``count == 1``).
    he_edge : (3T,) edge index of each half-edge.
    forward : (3T,) bool, half-edge runs from the lower to the higher node index.
    opposite : (3T,) vertex opposite each half-edge.
    """

    def __init__(self, triangles, n_nodes):
        src = triangles.ravel()
        dst = triangles[:, [1, 2, 0]].ravel()
        self.opposite = triangles[:, [2, 0, 1]].ravel()
        self.forward = src < dst
        lo, hi = np.where(self.forward, src, dst), np.where(self.forward, dst, src)
        key = lo * np.int64(n_nodes) + hi
        order = np.argsort(key)  # the order within an edge does not matter
        ks = key[order]
        start = np.flatnonzero(np.r_[True, ks[1:] != ks[:-1]])
        self.count = np.diff(np.r_[start, len(ks)])
        self.edges = np.column_stack(np.divmod(ks[start], np.int64(n_nodes)))
        self.he_first = order[start]
        nxt = np.minimum(start + 1, len(order) - 1)
        self.he_second = np.where(self.count >= 2, order[nxt], -1)
        self.he_edge = np.empty(len(order), dtype=np.int64)
        self.he_edge[order] = np.repeat(np.arange(len(start)), self.count)
        self._hinges = None

    def interior(self):
        """Indices of edges shared by exactly two triangles."""
        return np.flatnonzero(self.count == 2)

    def misoriented(self):
        """Interior edges whose two triangles traverse them in the same direction."""
        e = self.interior()
        return e[self.forward[self.he_first[e]] == self.forward[self.he_second[e]]]

    def hinges(self):
        """(H, 4) rows (a, b, c, d): triangles (a, b, c) and (d, c, b), b < c, sorted by edge."""
        if self._hinges is None:
            self._hinges = _readonly(self._make_hinges())
        return self._hinges

    def _make_hinges(self):
        e = self.interior()
        h1, h2 = self.he_first[e], self.he_second[e]
        fwd = self.forward[h1]  # h1 runs b -> c (b < c): it belongs to triangle (a, b, c)
        a = np.where(fwd, self.opposite[h1], self.opposite[h2])
        d = np.where(fwd, self.opposite[h2], self.opposite[h1])
        return np.column_stack([a, self.edges[e, 0], self.edges[e, 1], d])

    def boundary(self, n_nodes):
        """Boundary mask (N,) bool of :func:`boundary_nodes` from this table."""
        mask = np.zeros(n_nodes, dtype=bool)
        mask[self.edges[self.count == 1].ravel()] = True
        mask[np.bincount(self.edges.ravel(), minlength=n_nodes) == 0] = True  # in no triangle
        return mask


def boundary_nodes(triangles, n_nodes):
    """Flag the nodes that lie on a boundary edge.

    Parameters
    ----------
    triangles : ndarray of int, shape (T, 3)
        Triangle node indices in ``[0, N)`` (orientation does not matter).
    n_nodes : int
        Number of nodes N.

    Returns
    -------
    boundary : ndarray of bool, shape (N,)
        True for nodes on an edge that belongs to a single triangle, and for nodes that
        belong to no triangle at all.

    Raises
    ------
    ValueError
        If ``triangles`` is not an integer array of shape (T, 3) or holds an index outside
        ``[0, N)``.

    Examples
    --------
    >>> boundary_nodes(np.array([[0, 1, 2], [0, 2, 3]]), 4).tolist()
    [True, True, True, True]
    >>> boundary_nodes(np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1]]), 5).tolist()  # a cone
    [False, True, True, True, True]
    """
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or not np.issubdtype(t.dtype, np.integer):
        raise ValueError(f"triangles must be an int array of shape (T, 3), got {t.shape}")
    n_nodes = int(n_nodes)
    if len(t) == 0:
        return np.ones(n_nodes, dtype=bool)
    if t.min() < 0 or t.max() >= n_nodes:
        raise ValueError(f"triangles hold node indices outside [0, {n_nodes})")
    return _Topology(t.astype(np.int64, copy=False), n_nodes).boundary(n_nodes)
