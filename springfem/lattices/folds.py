"""Fold lines: chosen lines of weak hinges or weak springs across a sheet.

A sheet shaped onto a surface of non-zero Gaussian curvature (a sphere cap, a saddle) must
change its metric, which an inextensible sheet can only fake by folding. A fold line makes
that cheap along chosen lines: the hinges whose shared edge lies on the line bend more
easily (``kind="hinges"``), or the springs along it stretch more easily (``kind="springs"``).

Lines are given in the sheet's flat reference (its ``points``, x and y, units of length):
each is a point, a unit direction and whether it is a ray (from the point, along the
direction) or a full line. An element is on a line when both ends of its edge (the shared
edge b-c of a hinge, the two nodes of a spring) lie within ``width`` of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Integral, Real

import numpy as np

__all__ = ["FOLD_PATTERNS", "FOLD_KINDS", "FoldLines", "fold_lines", "pattern_lines"]

#: Line patterns of :func:`pattern_lines`.
FOLD_PATTERNS = ("radial", "parallel", "cross")

#: What a fold line weakens.
FOLD_KINDS = ("hinges", "springs")


@dataclass(frozen=True)
class FoldLines:
    """The hinges and springs on a set of fold lines.

    Attributes
    ----------
    lines : ndarray, shape (L, 2, 2)
        Point and unit direction of each line (flat x, y; units of length).
    rays : ndarray of bool, shape (L,)
        Which lines are rays (start at their point) rather than full lines.
    hinges : ndarray of bool, shape (H,)
        The lattice's hinges (rows of :meth:`Lattice.hinges`) whose shared edge is on a line.
    springs : ndarray of bool, shape (S,)
        The lattice's springs on a line.
    """

    lines: np.ndarray
    rays: np.ndarray
    hinges: np.ndarray
    springs: np.ndarray

    def __repr__(self):
        return (f"FoldLines({len(self.lines)} lines, {int(self.hinges.sum())} hinges, "
                f"{int(self.springs.sum())} springs)")

    def hinge_factor(self, weakening):
        """Per-hinge factor, shape (H,): ``weakening`` on the lines, 1 elsewhere.

        Multiply a hinge constant by it: ``Model(lat, bending="paper", C=C * factor)``.
        """
        return np.where(self.hinges, _weakening(weakening), 1.0)

    def weaken_springs(self, lattice, weakening):
        """A copy of ``lattice`` whose springs on the lines have their stiffness times
        ``weakening``."""
        stiffness = np.where(self.springs, _weakening(weakening), 1.0) * lattice.stiffness
        return lattice._derive(stiffness=stiffness)


def _weakening(value):
    if isinstance(value, bool) or not isinstance(value, Real) or not 0 < value <= 1:
        raise ValueError(f"weakening must be a number in (0, 1], got {value!r}")
    return float(value)


def pattern_lines(points, pattern="radial", count=None, angle=0.0):
    """Lines of a named pattern through the centre of a flat sheet.

    Parameters
    ----------
    points : array_like, shape (N, 2) or (N, 3)
        Flat node positions.
    pattern : {"radial", "parallel", "cross"}
        ``radial``: ``count`` rays from the central node at equal angles, the first at
        ``angle`` (for sphere caps); ``parallel``: ``count`` lines at direction ``angle``,
        about evenly spaced across the sheet, each through a node; ``cross``: ``count``
        full lines through the central node at equal angles (for saddles). The central
        node is the one nearest the centre of the bounding box. On the triangular-lattice
        builders the edges run at multiples of 60 degrees: radial 6 and cross 3 at angle 0
        follow them, other counts do not.
    count : int
        Number of lines, >= 1 (default 6 rays for ``radial``, 3 lines for ``cross``).
    angle : float
        Direction of the first line (radians from the x axis).

    Returns
    -------
    lines : ndarray, shape (count, 2, 2)
        Point and unit direction of each line.
    rays : ndarray of bool, shape (count,)
    """
    if pattern not in FOLD_PATTERNS:
        raise ValueError(f"pattern must be one of {FOLD_PATTERNS}, got {pattern!r}")
    if count is None:
        count = {"radial": 6, "cross": 3, "parallel": 3}[pattern]
    if isinstance(count, bool) or not isinstance(count, Integral) or count < 1:
        raise ValueError(f"count must be an integer >= 1, got {count!r}")
    xy = np.asarray(points, dtype=float)[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre = xy[np.argmin(np.linalg.norm(xy - 0.5 * (lo + hi), axis=1))]
    if pattern == "parallel":
        u = np.array([np.cos(angle), np.sin(angle)])
        normal = np.array([-u[1], u[0]])
        across = (xy - centre) @ normal
        wanted = np.linspace(across.min(), across.max(), count + 2)[1:-1]
        # each line through the node whose offset is closest to the evenly spaced one
        offsets = across[np.argmin(np.abs(across[None, :] - wanted[:, None]), axis=1)]
        starts = centre + offsets[:, None] * normal
        return np.stack([starts, np.broadcast_to(u, starts.shape)], axis=1), np.zeros(count, bool)
    step = (2.0 if pattern == "radial" else 1.0) * np.pi / count
    phi = angle + step * np.arange(count)
    dirs = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    starts = np.broadcast_to(centre, dirs.shape)
    return np.stack([starts, dirs], axis=1), np.full(count, pattern == "radial")


def fold_lines(lattice, pattern="radial", count=None, *, angle=0.0, lines=None, rays=None,
               width=0.25):
    """The hinges and springs of ``lattice`` on fold lines.

    Parameters
    ----------
    lattice : Lattice
        Its ``points`` are the flat reference the lines are drawn in.
    pattern, count, angle
        Named lines (:func:`pattern_lines`), unless ``lines`` is given.
    lines : array_like, shape (L, 2, 2), optional
        Explicit lines: point and direction (normalised here) of each.
    rays : array_like of bool, shape (L,), optional
        With ``lines``: which are rays (default none).
    width : float
        How far from a line (units of the lattice spacing ``a``) both ends of an element's
        edge may lie.

    Returns
    -------
    FoldLines

    Raises
    ------
    ValueError
        If a line runs along no hinge edge: a fold must follow the mesh's edges.

    Examples
    --------
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(7, 7)
    >>> fold_lines(lat, lines=[[[0, 3 * np.sqrt(3) / 2], [1, 0]]])  # along row 3
    FoldLines(1 lines, 6 hinges, 6 springs)
    """
    if lines is None:
        lines, rays = pattern_lines(lattice.points, pattern, count, angle)
    else:
        lines = np.array(lines, dtype=float)
        if lines.ndim != 3 or lines.shape[1:] != (2, 2):
            raise ValueError(f"lines must have shape (L, 2, 2), got {lines.shape}")
        norm = np.linalg.norm(lines[:, 1], axis=1)
        if not np.all(np.isfinite(lines)) or np.any(norm == 0):
            raise ValueError("lines need finite points and non-zero directions")
        lines[:, 1] /= norm[:, None]
        rays = np.zeros(len(lines), bool) if rays is None else np.asarray(rays, dtype=bool)
        if rays.shape != (len(lines),):
            raise ValueError(f"rays must have shape ({len(lines)},), got {rays.shape}")
    if isinstance(width, bool) or not isinstance(width, Real) or not width > 0:
        raise ValueError(f"width must be a number > 0, got {width!r}")
    near = _near_lines(np.asarray(lattice.points)[:, :2], lines, rays, width * lattice.a)
    h = lattice.hinges()
    on_hinge = near[h[:, 1]] & near[h[:, 2]]          # (H, L)
    empty = np.flatnonzero(~on_hinge.any(axis=0))
    if len(empty):
        raise ValueError(
            f"fold line(s) {empty.tolist()} run along no hinge edge (both ends within "
            f"{width} a): a line must follow the mesh's edges (on the triangular-lattice "
            "builders, directions at multiples of 60 degrees through a node)")
    s = lattice.springs
    springs = (near[s[:, 0]] & near[s[:, 1]]).any(axis=1)
    return FoldLines(lines, rays, on_hinge.any(axis=1), springs)


def _near_lines(xy, lines, rays, tol):
    """(N, L) bool: node within ``tol`` of each line (of the ray's half, for rays)."""
    rel = xy[:, None, :] - lines[None, :, 0]                 # (N, L, 2)
    along = np.einsum("nlk,lk->nl", rel, lines[:, 1])
    across = np.abs(rel[..., 0] * lines[None, :, 1, 1] - rel[..., 1] * lines[None, :, 1, 0])
    return (across <= tol) & (~rays[None, :] | (along >= -tol))
