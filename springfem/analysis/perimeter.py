"""Node classes of a sheet: its corners (acute and obtuse), the rest of its boundary, interior.

A finite sheet's floppy modes live on its perimeter, most of all at its corners, so
floppiness is summarised per class. The classes are found from the reference
(flat) geometry of the lattice, not from its node degrees: on the zig-zag sides of a
triangular patch every other node has three neighbours, like an obtuse corner, yet the side
is straight at the scale of the sheet.

The rule. Walk each boundary loop with the sheet on the left (the triangles' orientation).
At boundary node b, with interior angle ``theta_b`` (the sum of its triangles' angles), the
boundary turns by ``tau_b = pi - theta_b``. A zig-zag side turns by +60 and -60 degrees at
alternate nodes: the filter ``s_b = tau_b / 2 + (tau_prev + tau_next) / 4`` (weights 1/4,
1/2, 1/4 along the loop) removes exactly such a period-2 alternation and keeps a loop's total
turning. A **corner** is a boundary node whose smoothed turning ``s_b`` exceeds 30 degrees and
is not smaller than that of either boundary neighbour. A corner is **acute** when its own
interior angle is below 90 degrees (a single triangle, two neighbours, on a triangular
lattice), **obtuse** otherwise (two triangles, three neighbours).

On an n x n patch of the builders the corners are the nodes (0, 0), (cols - 1, 0),
(0, rows - 1) and (cols - 1, rows - 1) (smoothed turning 45 degrees each, 30 at their boundary
neighbours, 0 along the sides): two acute, two obtuse. The smoothing spans two boundary nodes
either side, so on strips with a side of fewer than four nodes neighbouring corners blur
into each other and the rule is not meant for them. A smooth boundary (a disk mesh) turns by
a few degrees per node and has no corners.
"""

from __future__ import annotations

import numpy as np

from springfem.analysis.geometry import corner_geometry

__all__ = ["NODE_CLASSES", "CORNER_TURN", "boundary_turning", "corner_nodes", "node_classes"]

#: Names of the node classes, in the order of the codes of :func:`node_classes`.
NODE_CLASSES = ("acute_corner", "obtuse_corner", "boundary", "interior")

#: Smallest smoothed turning of a corner (radians): 30 degrees.
CORNER_TURN = np.pi / 6


def _boundary_links(triangles, n_nodes):
    """Next and previous node along the boundary (sheet on the left); -1 off the boundary."""
    src = triangles.ravel()
    dst = triangles[:, [1, 2, 0]].ravel()
    key = np.minimum(src, dst).astype(np.int64) * n_nodes + np.maximum(src, dst)
    _, inv, count = np.unique(key, return_inverse=True, return_counts=True)
    once = count[inv.ravel()] == 1  # half-edges of boundary edges
    nxt = np.full(n_nodes, -1)
    prv = np.full(n_nodes, -1)
    nxt[src[once]] = dst[once]
    prv[dst[once]] = src[once]
    return nxt, prv


def boundary_turning(lattice, x=None):
    """Interior angle, turning and smoothed turning of the boundary at every node.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
        Its triangles (consistently oriented).
    x : array_like, shape (N, 3), optional
        Positions to measure (default the reference ``lattice.points``).

    Returns
    -------
    theta : ndarray, shape (N,)
        Sum of the triangle angles at each node (radians; 2 pi inside a flat sheet).
    tau : ndarray, shape (N,)
        ``pi - theta`` on the boundary, 0 elsewhere (radians).
    smoothed : ndarray, shape (N,)
        ``tau_b / 2 + (tau_prev + tau_next) / 4`` along the boundary loop, 0 elsewhere.

    Examples
    --------
    >>> from springfem import lattices
    >>> theta, tau, s = boundary_turning(lattices.equilateral(4, 4))
    >>> np.round(np.degrees(s[[0, 1, 3, 4]])).tolist()  # corner, bottom side, corner, left side
    [45.0, 30.0, 45.0, 15.0]
    """
    x = lattice.points if x is None else np.asarray(x, dtype=float).reshape(-1, 3)
    n = lattice.n_nodes
    t = np.asarray(lattice.triangles)
    _, angles = corner_geometry(x, t)
    theta = np.bincount(t.ravel(), angles.ravel(), minlength=n)
    nxt, prv = _boundary_links(t, n)
    on = nxt >= 0
    tau = np.where(on, np.pi - theta, 0.0)
    smoothed = np.where(on, 0.5 * tau + 0.25 * (tau[prv] + tau[nxt]), 0.0)
    return theta, tau, smoothed


def corner_nodes(lattice, x=None):
    """The corners of the sheet (module docstring), ascending node indices.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
    x : array_like, shape (N, 3), optional
        Positions that define the geometry (default the reference ``lattice.points``).

    Returns
    -------
    ndarray of int, shape (n_corners,)

    Examples
    --------
    >>> from springfem import lattices
    >>> corner_nodes(lattices.equilateral(7, 7)).tolist()  # (0, 0), (6, 0), (0, 6), (6, 6)
    [0, 6, 42, 48]
    """
    _, _, s = boundary_turning(lattice, x)
    nxt, prv = _boundary_links(np.asarray(lattice.triangles), lattice.n_nodes)
    on = nxt >= 0
    corner = on & (s > CORNER_TURN) & (s >= s[prv]) & (s >= s[nxt])
    return np.flatnonzero(corner)


def node_classes(lattice, x=None):
    """Class of every node: 0 acute corner, 1 obtuse corner, 2 other boundary, 3 interior.

    Parameters
    ----------
    lattice, x
        As :func:`corner_nodes` takes them.

    Returns
    -------
    ndarray of int, shape (N,)
        Index into :data:`NODE_CLASSES`. Boundary nodes are those of
        :meth:`~springfem.lattices.Lattice.boundary_nodes`; corners those of
        :func:`corner_nodes`, acute when their interior angle is below 90 degrees.

    Examples
    --------
    >>> from springfem import lattices
    >>> c = node_classes(lattices.equilateral(4, 4))
    >>> [NODE_CLASSES[k] for k in c[[0, 3, 12, 15, 1, 5]]]  # doctest: +NORMALIZE_WHITESPACE
    ['acute_corner', 'obtuse_corner', 'obtuse_corner', 'acute_corner', 'boundary', 'interior']
    """
    theta, _, _ = boundary_turning(lattice, x)
    out = np.where(lattice.boundary_nodes(), 2, 3)
    corners = corner_nodes(lattice, x)
    out[corners] = np.where(theta[corners] < 0.5 * np.pi, 0, 1)
    return out
