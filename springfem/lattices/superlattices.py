"""Hierarchical frustration: frustrating patterns superposed at growing wavelengths.

A frustrated sheet of spacing ``a`` relieves its metric excess by a relief of height about
``a sqrt(excess)``: its thickness is set by the lattice scale, and a sheet much wider than
``a`` is thin for its width. Superposing the same kind of frustration on coarser
triangular superlattices of spacings ``lambda_k = a b^k`` (``k = 1 .. levels``) adds relief
at every scale: with the same relative excess at every level, each level's relief scales
with its wavelength.

Each level is a *metric excess* read off a coarse triangular lattice. Its coarse springs get
rest lengths by a pattern (the puckered rule of :func:`springfem.lattices.puckered` at the
coarse scale, or a random excess per coarse cell); the three rest lengths of a coarse
triangle define the flat metric ``G`` (2 x 2) with ``e^T G e = L_e^2`` for its three edge
vectors ``e``. A fine spring of flat vector ``d`` whose midpoint lies in that triangle has
its rest length multiplied by ``sqrt(d^T G d) / |d|``; the factors of all levels multiply.
Along a coarse edge the fine rest lengths therefore add up to the coarse one.

Coarse lattice ``k`` shares the fine lattice's orientation and its node (0, 0): with an
integer ratio ``b`` its nodes are fine nodes.
"""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np

from .grids import PUCKERED_EXCESS, _grid, colour, puckered, random
from .lattice import Lattice
from .validation import _positive

__all__ = ["PATTERNS", "BASES", "triangle_metric", "superlattice_factor", "hierarchical"]

#: Patterns of a coarse level (option ``pattern``).
PATTERNS = ("puckered", "random")

#: Lattice-scale patterns a hierarchical sheet starts from (option ``base``).
BASES = ("puckered", "random", "equilateral")


#: Spread of the random excess per coarse cell at amplitude 1 (that of
#: :func:`springfem.lattices.random`: uniform on [-0.05, 0.05]).
RANDOM_SPREAD = 0.1

_SQRT3 = np.sqrt(3.0)


def triangle_metric(edges, lengths):
    """The flat metric of triangles from their edge vectors and rest lengths.

    Parameters
    ----------
    edges : array_like, shape (T, 3, 2)
        The three edge vectors of each triangle in the flat plane (units of length).
    lengths : array_like, shape (T, 3)
        Their rest lengths.

    Returns
    -------
    G : ndarray, shape (T, 2, 2)
        Symmetric, with ``edges[t, i] @ G[t] @ edges[t, i] == lengths[t, i] ** 2``.

    Raises
    ------
    ValueError
        If a triangle's edges are degenerate (collinear), so that no metric fits.

    Examples
    --------
    >>> e = [[[1, 0], [-0.5, np.sqrt(3) / 2], [-0.5, -np.sqrt(3) / 2]]]
    >>> (np.round(triangle_metric(e, [[2, 2, 2]]), 12) + 0.0).tolist()  # scaling by 2
    [[[4.0, 0.0], [0.0, 4.0]]]
    """
    e = np.asarray(edges, dtype=float)
    L = np.asarray(lengths, dtype=float)
    ex, ey = e[..., 0], e[..., 1]
    A = np.stack([ex * ex, 2.0 * ex * ey, ey * ey], axis=-1)  # (T, 3, 3): G11, G12, G22
    det = np.linalg.det(A)
    scale = np.max(np.abs(A), axis=(1, 2)) ** 3
    if np.any(~(np.abs(det) > 1e-12 * scale)):
        raise ValueError("degenerate triangle: its edges fix no metric")
    g = np.linalg.solve(A, (L * L)[..., None])[..., 0]
    return np.stack([g[:, [0, 1]], g[:, [1, 2]]], axis=1)


def _coarse_cells(xy, spacing):
    """Coarse triangle of each point: its three corner nodes in axial coordinates.

    Returns ``(corners, upper)``: corners (n, 3, 2) integer axial (p, r) of the coarse
    lattice ``spacing (p + r/2, r sqrt(3)/2)``, counter-clockwise; ``upper`` (n,) bool.
    """
    s = (xy[:, 0] - xy[:, 1] / _SQRT3) / spacing
    t = (2.0 * xy[:, 1] / _SQRT3) / spacing
    p0, r0 = np.floor(s), np.floor(t)
    upper = (s - p0) + (t - r0) >= 1.0
    lower_c = np.stack([[0, 0], [1, 0], [0, 1]])
    upper_c = np.stack([[1, 0], [1, 1], [0, 1]])
    offsets = np.where(upper[:, None, None], upper_c, lower_c)
    corners = np.stack([p0, r0], axis=-1)[:, None, :].astype(np.int64) + offsets
    return corners, upper


def _coarse_rest(corners, spacing, pattern, excess, rng_seed):
    """Rest lengths (n, 3) of the edges (0-1, 1-2, 2-0) of coarse triangles."""
    p, r = corners[..., 0], corners[..., 1]
    ends = [(0, 1), (1, 2), (2, 0)]
    if pattern == "puckered":
        # colour of axial (p, r) is (p - r) mod 3 (the rule of grids.colour).
        col = (p - r) % 3
        rest = np.empty(corners.shape[:2])
        d_m, d_l = excess
        for k, (u, v) in enumerate(ends):
            cu, cv = col[:, u], col[:, v]
            centre = (cu == 0) | (cv == 0)
            rim = np.where(cu == 0, cv, cu)
            rest[:, k] = np.where(centre, np.where(rim == 1, 1.0 + d_m, 1.0 + d_l), 1.0)
        return spacing * rest
    # random: one isotropic excess per coarse cell
    return spacing * np.repeat((1.0 + excess * _cell_uniform(corners, rng_seed))[:, None], 3,
                               axis=1)


def _cell_uniform(corners, seed):
    """Uniform [-0.5, 0.5) per coarse cell, one draw per cell of the cells' bounding range."""
    p, r = corners[:, 0, 0], corners[:, 0, 1]
    upper = (corners[:, 1, 1] == r + 1).astype(np.int64)
    p, r = p - p.min(initial=0), r - r.min(initial=0)
    shape = (int(p.max(initial=0)) + 1, int(r.max(initial=0)) + 1, 2)
    draws = np.random.default_rng(seed).random(shape) - 0.5
    return draws[p, r, upper]


def superlattice_factor(points, springs, spacing, pattern="puckered", amplitude=1.0, seed=0):
    """Rest-length factors of the metric excess of one coarse level.

    Parameters
    ----------
    points : array_like, shape (N, 2) or (N, 3)
        Flat node positions (x, y; units of length).
    springs : array_like of int, shape (S, 2)
    spacing : float
        Coarse lattice spacing (units of length).
    pattern : {"puckered", "random"}
        ``puckered``: the puckered rule at the coarse scale (unrotated), relative excesses
        those of the default puckered sheet
        (:data:`~springfem.lattices.grids.PUCKERED_EXCESS`) times ``amplitude``; ``random``:
        an isotropic excess per coarse cell, uniform of spread :data:`RANDOM_SPREAD` times
        ``amplitude``.
    amplitude : float
        Scale of the excess (0: none).
    seed : int
        Of the random pattern.

    Returns
    -------
    ndarray, shape (S,)
        ``sqrt(d^T G d) / |d|`` for each spring's flat vector ``d`` and the metric ``G`` of
        the coarse triangle holding its midpoint.
    """
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    xy = np.asarray(points, dtype=float)[:, :2]
    springs = np.asarray(springs)
    d = xy[springs[:, 1]] - xy[springs[:, 0]]
    corners, _ = _coarse_cells(0.5 * (xy[springs[:, 0]] + xy[springs[:, 1]]), spacing)
    p, r = corners[..., 0], corners[..., 1]
    cxy = spacing * np.stack([p + 0.5 * r, 0.5 * _SQRT3 * r], axis=-1)  # (S, 3, 2)
    edges = cxy[:, [1, 2, 0]] - cxy
    if pattern == "puckered":
        excess = tuple(amplitude * v for v in PUCKERED_EXCESS)
    else:
        excess = amplitude * RANDOM_SPREAD
    G = triangle_metric(edges, _coarse_rest(corners, spacing, pattern, excess, seed))
    return np.sqrt(np.einsum("si,sij,sj->s", d, G, d)) / np.linalg.norm(d, axis=1)


def hierarchical(rows, cols, levels=2, ratio=3, amplitudes=None, *, base="puckered",
                 pattern="puckered", seed=0, a=1.0, k=1.0):
    """A triangular patch frustrated at the lattice scale and on ``levels`` superlattices.

    Parameters
    ----------
    rows, cols : int
        Number of rows and of nodes per row, both >= 2 (layout of the builders in
        :mod:`springfem.lattices.grids`).
    levels : int
        Number of coarse levels (0: the base lattice alone).
    ratio : float
        Ratio ``b`` > 1 of successive wavelengths: level ``k`` has spacing ``a b^k``.
    amplitudes : sequence of float, optional
        Excess amplitude of each coarse level (default 1 for all: the same relative excess
        at every scale, so that each level's relief scales with its wavelength).
    base : {"puckered", "random", "equilateral"}
        The lattice-scale pattern (the default builders; ``equilateral`` for none).
    pattern : {"puckered", "random"}
        The pattern of every coarse level (:func:`superlattice_factor`).
    seed : int
        Of the random base (:func:`springfem.lattices.random`) and of random levels (level
        ``k`` uses ``seed + k``).
    a : float
        Lattice spacing.
    k : float
        Spring stiffness.

    Returns
    -------
    Lattice
        With the base builder's point data; rest lengths those of the base times the
        factors of every level (:func:`superlattice_factor`).

    Examples
    --------
    >>> lat = hierarchical(10, 10, levels=1, ratio=3, base="equilateral")
    >>> sorted(set(lat.rest_length.round(6).tolist()))  # the coarse puckered excesses
    [1.0, 1.05, 1.15]
    """
    if isinstance(levels, bool) or not isinstance(levels, Integral) or levels < 0:
        raise ValueError(f"levels must be an integer >= 0, got {levels!r}")
    if isinstance(ratio, bool) or not isinstance(ratio, Real) or not ratio > 1.0:
        raise ValueError(f"ratio must be a number > 1, got {ratio!r}")
    amplitudes = [1.0] * levels if amplitudes is None else [float(v) for v in amplitudes]
    if len(amplitudes) != levels:
        raise ValueError(f"amplitudes must have {levels} entries (one per level), "
                         f"got {len(amplitudes)}")
    if not all(np.isfinite(v) and v >= 0 for v in amplitudes):
        raise ValueError(f"amplitudes must be finite and >= 0, got {amplitudes}")
    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    if pattern not in PATTERNS:
        raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")
    a = _positive(a, "a")
    if base == "puckered":
        lat = puckered(rows, cols, a=a, k=k)
    elif base == "random":
        lat = random(rows, cols, seed=seed, a=a, k=k)
    else:
        points, tri, springs, pdata = _grid(rows, cols, a)
        pdata.update(colour=colour(pdata["col"], pdata["row"]))
        lat = Lattice(points, tri, springs, a, _positive(k, "k"), point_data=pdata, a=a)
    rest = lat.rest_length.copy()
    for level in range(levels):
        rest *= superlattice_factor(lat.points, lat.springs, a * ratio ** (level + 1), pattern,
                                    amplitudes[level], seed + level + 1)
    return Lattice(lat.points, lat.triangles, lat.springs, rest, lat.stiffness,
                   point_data=lat.point_data, a=a)
