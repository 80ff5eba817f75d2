"""Named sets of nodes: the corners of a sheet, the nodes in a box or a circle (in x, y).

The boundary itself is :meth:`Lattice.boundary_nodes`. Boxes and circles are in x and y of
the given positions (for a scene: the lattice's own points), edges included to a tolerance
of :data:`EDGE_TOL` times the lattice spacing, so that a box drawn through a row of nodes
catches the row although its coordinates carry rounding.

Examples
--------
>>> from springfem.lattices import equilateral
>>> lat = equilateral(3, 4)
>>> corner_nodes(lat).tolist()
[0, 3, 8, 11]
>>> box_nodes(lat.points, [0, 1, 0, 0], lat.a).tolist()
[0, 1]
"""

from __future__ import annotations

import numpy as np

__all__ = ["corner_nodes", "box_nodes", "circle_nodes", "EDGE_TOL"]

#: Box and circle edges are widened by this times the spacing ``a``.
EDGE_TOL = 1e-9


def corner_nodes(lattice):
    """The four corners of a sheet: its extreme nodes along the two diagonals.

    With ``row`` and ``col`` point data (the builders' sheets) the corners are the first
    and last nodes of the first and last rows; otherwise the nodes of the lattice's points
    extremal in x + y (smallest and largest) and x - y (largest and smallest), which for a
    rectangular mesh are its four corners. The first such node is taken on a tie.

    Parameters
    ----------
    lattice : Lattice

    Returns
    -------
    ndarray of int64
        The distinct corner nodes, sorted (four, fewer for a sheet too small to have
        four).
    """
    pd = lattice.point_data
    if "row" in pd and "col" in pd:
        row, col = np.asarray(pd["row"]), np.asarray(pd["col"])
        corners = []
        for r in (row.min(), row.max()):
            in_row = np.flatnonzero(row == r)
            corners += [in_row[np.argmin(col[in_row])], in_row[np.argmax(col[in_row])]]
        return np.unique(corners)
    x, y = lattice.points[:, 0], lattice.points[:, 1]
    return np.unique([np.argmin(x + y), np.argmax(x - y), np.argmax(x + y), np.argmin(x - y)])


def box_nodes(points, box, a=1.0):
    """Nodes with ``xmin <= x <= xmax`` and ``ymin <= y <= ymax`` (edges included).

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    box : sequence of 4 floats
        ``[xmin, xmax, ymin, ymax]``.
    a : float
        Spacing: the edges are widened by ``EDGE_TOL * a``.

    Returns
    -------
    ndarray of int64
        Sorted node indices.
    """
    xmin, xmax, ymin, ymax = box
    tol = EDGE_TOL * a
    x, y = points[:, 0], points[:, 1]
    inside = (x >= xmin - tol) & (x <= xmax + tol) & (y >= ymin - tol) & (y <= ymax + tol)
    return np.flatnonzero(inside)


def circle_nodes(points, centre, radius, a=1.0):
    """Nodes whose (x, y) is at most ``radius`` from ``centre`` (the circle included).

    Parameters
    ----------
    points : ndarray, shape (N, 3)
    centre : sequence of 2 floats
    radius : float
    a : float
        Spacing: the radius is widened by ``EDGE_TOL * a``.

    Returns
    -------
    ndarray of int64
        Sorted node indices.
    """
    d = np.hypot(points[:, 0] - centre[0], points[:, 1] - centre[1])
    return np.flatnonzero(d <= radius + EDGE_TOL * a)
