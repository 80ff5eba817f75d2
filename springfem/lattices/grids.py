"""Builders of triangular-lattice patches and the colouring of the puckered sheets.

The builders (docs/model.md) make ``rows`` rows of ``cols`` nodes; node ``i`` of row ``j``
has index ``j * cols + i`` and sits at ``(i + (j mod 2) / 2, j sqrt(3) / 2) a`` with
``z = 0``; triangles are counter-clockwise seen from +z. Such a patch has

- ``N = rows * cols`` nodes,
- ``S = rows * (cols - 1) + (rows - 1) * (2 * cols - 1)`` mesh edges (springs),
- ``T = 2 * (rows - 1) * (cols - 1)`` triangles,
- ``H = S - 2 * (rows + cols - 2)`` interior edges (hinges).

Springs of the builders are the mesh edges sorted lexicographically (the order of
:meth:`~springfem.lattices.Lattice.edges`), which is the order in which :func:`random`
draws its rest lengths. :func:`colour` and :func:`puckered_rest` are the rules of the
puckered sheets, shared with the periodic cells of :mod:`springfem.analysis.periodic`.

Examples
--------
>>> lat = equilateral(4, 5)
>>> lat.n_nodes, lat.n_springs, lat.n_triangles, len(lat.hinges())
(20, 43, 24, 29)
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np

from .lattice import Lattice
from .validation import _positive

__all__ = [
    "SQRT3",
    "equilateral",
    "random",
    "colour",
    "puckered_rest",
    "puckered",
    "puckered_symmetric",
    "puckered_equal",
    "puckered_scaled",
    "apex_rims",
    "PUCKERED_EXCESS",
]

SQRT3 = np.sqrt(3.0)
"""sqrt(3): the row spacing of the builders is ``SQRT3 / 2 * a``."""


def _check_grid(rows, cols):
    for name, v in (("rows", rows), ("cols", cols)):
        if isinstance(v, bool) or not isinstance(v, Integral) or v < 2:
            raise ValueError(f"{name} must be an integer >= 2, got {v!r}")
    return int(rows), int(cols)


def _grid_triangles(rows, cols):
    """Counter-clockwise triangles of the offset-row patch, two per cell, row by row."""
    jj, ii = np.meshgrid(np.arange(rows - 1), np.arange(cols - 1), indexing="ij")
    n = (jj * cols + ii).ravel()
    odd = (jj % 2 == 1).ravel()
    # even rows: row j+1 is shifted right, so the up triangle's apex is node i of row j+1
    up = np.column_stack([n, n + 1, n + cols + odd])
    down = np.column_stack([n + ~odd, n + cols + 1, n + cols])
    return np.stack([up, down], axis=1).reshape(-1, 3)


def _grid_springs(rows, cols):
    """Mesh edges of the patch, sorted lexicographically (the order of Lattice.edges)."""
    n = np.arange(rows * cols)
    j, i = np.divmod(n, cols)
    odd, below_top = j % 2 == 1, j < rows - 1
    # higher neighbours of node n, in increasing index order
    other = np.column_stack([n + 1, n + cols - 1, n + cols, n + cols + 1])
    ok = np.column_stack([
        i < cols - 1,
        below_top & ~odd & (i >= 1),
        below_top,
        below_top & odd & (i < cols - 1),
    ])
    return np.column_stack([np.broadcast_to(n[:, None], ok.shape)[ok], other[ok]])


def _grid(rows, cols, a):
    """Points, triangles, springs and (row, col) point data of a rows x cols patch."""
    rows, cols = _check_grid(rows, cols)
    a = _positive(a, "a")
    j, i = np.divmod(np.arange(rows * cols), cols)
    points = np.column_stack([(i + 0.5 * (j % 2)) * a, j * (SQRT3 / 2) * a, np.zeros(len(i))])
    return points, _grid_triangles(rows, cols), _grid_springs(rows, cols), {"row": j, "col": i}


def equilateral(rows, cols, a=1.0, *, k=1.0):
    """Triangular lattice whose springs (the mesh edges) all have rest length ``a``.

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    a : float
        Lattice spacing (and rest length).
    k : float
        Spring stiffness.

    Returns
    -------
    Lattice
        Flat, at zero energy; ``N = rows cols``, ``S = rows (cols - 1) + (rows - 1)(2 cols - 1)``,
        ``T = 2 (rows - 1)(cols - 1)``; point data ``row``, ``col``.

    Examples
    --------
    >>> equilateral(3, 3).rest_length[:3]
    array([1., 1., 1.])
    """
    points, tri, springs, pdata = _grid(rows, cols, a)
    return Lattice(points, tri, springs, float(a), _positive(k, "k"), point_data=pdata, a=a)


def random(rows, cols, spread=0.1, seed=0, a=1.0, *, k=1.0):
    """Triangular lattice with random rest lengths ``a (1 + spread u)``, u ~ U[-0.5, 0.5].

    One u is drawn per spring, in spring order, from ``np.random.default_rng(seed)``.

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    spread : float
        Relative width of the distribution, ``0 <= spread < 2`` (rest lengths stay positive).
    seed : int or numpy.random.Generator or None
        Seed for ``np.random.default_rng``.
    a : float
        Lattice spacing.
    k : float
        Spring stiffness.

    Examples
    --------
    >>> lat = random(4, 4, spread=0.1, seed=1)
    >>> bool(np.all(np.abs(lat.rest_length - 1) <= 0.05))
    True
    """
    if isinstance(spread, bool) or not isinstance(spread, Real) or not 0 <= spread < 2:
        raise ValueError(f"spread must be a number with 0 <= spread < 2, got {spread!r}")
    points, tri, springs, pdata = _grid(rows, cols, a)
    u = np.random.default_rng(seed).uniform(-0.5, 0.5, len(springs))
    return Lattice(points, tri, springs, a * (1 + spread * u), _positive(k, "k"),
                   point_data=pdata, a=a)


def colour(i, j):
    """Proper 3-colouring of the triangular lattice used by the puckered sheets.

    Parameters
    ----------
    i, j : int or ndarray of int
        Column (position in its row) and row of a node, as in the builders; any shapes
        that broadcast.

    Returns
    -------
    int or ndarray of int
        ``(q - r) mod 3`` with axial coordinates ``q = i - floor(j / 2)``, ``r = j``, in
        {0, 1, 2}; node (0, 0) has colour 0 and the two ends of every mesh edge differ.

    Examples
    --------
    >>> colour(np.arange(4), 0).tolist(), colour(np.arange(4), 1).tolist()
    ([0, 1, 2, 0], [2, 0, 1, 2])
    """
    return (i - j // 2 - j) % 3


def puckered_rest(on_centre, rim_colour, swapped, a_m, a_l, a):
    """Rest lengths of the puckered rule, one per spring.

    Parameters
    ----------
    on_centre : ndarray of bool, shape (S,)
        The spring touches a hexagon centre (a colour-0 apex).
    rim_colour : ndarray of int, shape (S,)
        Colour (:func:`colour`) of the spring's other (rim) end; only read where
        ``on_centre``.
    swapped : ndarray of bool, shape (S,)
        The centre lies in a rotated column, where a_m and a_l trade places.
    a_m, a_l : float
        Centre-to-colour-1 and centre-to-colour-2 rest lengths, in units of ``a``.
    a : float
        Lattice spacing (units of length).

    Returns
    -------
    ndarray of float, shape (S,)
        ``a_m a`` for centre-to-colour-1 springs, ``a_l a`` for centre-to-colour-2 springs
        (the other way round where ``swapped``), ``a`` for rim-rim springs.

    Examples
    --------
    >>> puckered_rest(np.array([True, True, True, False]), np.array([1, 2, 1, 1]),
    ...               np.array([False, False, True, False]), 1.05, 1.15, 2.0).tolist()
    [2.1, 2.3, 2.3, 2.0]
    """
    medium = (rim_colour == 1) != swapped
    return np.where(on_centre, np.where(medium, a_m, a_l), 1.0) * a


def puckered(rows, cols, a_m=1.05, a_l=1.15, rotate=True, a=1.0, *, k=1.0):
    """Puckered lattice: hexagon centres with alternating lengthened springs.

    Nodes are coloured ``(q - r) mod 3`` (:func:`colour`; axial q = i - floor(j/2), r = j;
    node (0, 0) has colour 0; plain ``(i - j) mod 3`` would not be a proper colouring).
    Colour-0 nodes with six neighbours are apexes (hexagon centres); all other nodes form
    the rims.
    Centre-to-colour-1 springs get rest length ``a_m a``, centre-to-colour-2 springs
    ``a_l a``, rim-rim springs ``a``. Centres lie in columns of constant x (spacing 1.5a);
    numbering the columns from the one of smallest x (index 0), with ``rotate=True`` the
    odd columns have a_m and a_l swapped (the pattern rotated by 60 degrees).

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2.
    a_m, a_l : float
        Rest lengths of the centre-to-colour-1 and centre-to-colour-2 springs, in units
        of ``a``. Use ``a_m = a_l`` for the symmetric pyramid (:func:`puckered_symmetric`)
        and ``a_m = a_l = 1`` for the all-equal sheet (:func:`puckered_equal`).
    rotate : bool
        Swap the assignment in every other column of centres; False gives the unrotated
        pattern (one pyramid per periodic cell).
    a : float
        Lattice spacing.
    k : float
        Spring stiffness.

    Returns
    -------
    Lattice
        Point data ``row``, ``col``, ``colour`` (int64) and ``apex`` (bool).

    Examples
    --------
    >>> lat = puckered(5, 5)
    >>> int(lat.point_data["apex"].sum()), sorted(set(lat.rest_length.round(2).tolist()))
    (3, [1.0, 1.05, 1.15])
    """
    a_m, a_l = _positive(a_m, "a_m"), _positive(a_l, "a_l")
    points, tri, springs, pdata = _grid(rows, cols, a)
    i, j = pdata["col"], pdata["row"]
    colours = colour(i, j)
    nbrs = np.bincount(springs.ravel(), minlength=len(points))
    apex = (colours == 0) & (nbrs == 6)
    swap = np.zeros(len(points), dtype=bool)
    if rotate and apex.any():
        column = (2 * (i - j // 2) + j) // 3  # x = 1.5 a column; exact for colour 0
        swap = apex & ((column - column[apex].min()) % 2 == 1)
    centre = np.where(apex[springs[:, 0]], springs[:, 0], springs[:, 1])
    rim = np.where(apex[springs[:, 0]], springs[:, 1], springs[:, 0])
    rest = puckered_rest(apex[springs].any(axis=1), colours[rim], swap[centre], a_m, a_l, a)
    pdata.update(colour=colours, apex=apex)
    return Lattice(points, tri, springs, rest, _positive(k, "k"), point_data=pdata, a=a)


def puckered_symmetric(rows, cols, a_p=1.1, a=1.0, *, k=1.0):
    """Symmetric pyramids: all six centre springs have rest length ``a_p a`` (a_m = a_l)."""
    return puckered(rows, cols, a_m=a_p, a_l=a_p, rotate=False, a=a, k=k)


def puckered_equal(rows, cols, a=1.0, *, k=1.0):
    """The puckered colouring with all rest lengths ``a`` (a_m = a_l = 1): a flat control."""
    return puckered(rows, cols, a_m=1.0, a_l=1.0, rotate=False, a=a, k=k)


#: Relative excesses ``a_m - 1`` and ``a_l - 1`` of the default puckered sheet.
PUCKERED_EXCESS = (0.05, 0.15)


def puckered_scaled(rows, cols, scale=1.0, rotate=True, a=1.0, *, k=1.0):
    """Puckered sheet with its excess scaled: lower (``scale < 1``) or higher pyramids.

    ``a_m = 1 + 0.05 scale`` and ``a_l = 1 + 0.15 scale`` (:data:`PUCKERED_EXCESS`): scale 1
    is :func:`puckered`'s default, 0 the flat all-equal sheet. A relaxed apex stands about
    ``a sqrt(2 excess)`` over its rim, so its height goes as ``sqrt(scale)``.

    Parameters
    ----------
    rows, cols : int
    scale : float
        Factor on both excesses, ``>= 0``.
    rotate, a, k
        As in :func:`puckered`.

    Examples
    --------
    >>> lat = puckered_scaled(5, 5, scale=0.5)
    >>> sorted(set(lat.rest_length.round(4).tolist()))
    [1.0, 1.025, 1.075]
    """
    if isinstance(scale, bool) or not isinstance(scale, Real) or not (np.isfinite(scale)
                                                                      and scale >= 0):
        raise ValueError(f"scale must be a finite number >= 0, got {scale!r}")
    d_m, d_l = PUCKERED_EXCESS
    return puckered(rows, cols, a_m=1.0 + d_m * scale, a_l=1.0 + d_l * scale, rotate=rotate,
                    a=a, k=k)


def apex_rims(lattice):
    """The apexes of a puckered lattice and the six rim nodes of each.

    Parameters
    ----------
    lattice : Lattice
        With point data ``apex`` (the puckered builders).

    Returns
    -------
    centres : ndarray of int, shape (m,)
    rims : ndarray of int, shape (m, 6)
        Mesh-edge neighbours of each centre, in increasing node order.

    Examples
    --------
    >>> c, r = apex_rims(puckered(5, 5))
    >>> c.tolist(), r.shape
    ([6, 13, 16], (3, 6))
    """
    if "apex" not in lattice.point_data:
        raise ValueError("the lattice has no 'apex' point data (build it with puckered())")
    centres = np.flatnonzero(lattice.point_data["apex"])
    e = lattice.edges()
    pairs = np.concatenate([e, e[:, ::-1]])
    pairs = pairs[np.isin(pairs[:, 0], centres)]
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return centres, pairs[:, 1].reshape(len(centres), 6)
