"""Self-intersection of a triangulated surface: does the sheet pass through itself?

Two triangles that share no node intersect when an edge of one crosses the other (the
generic, non-coplanar case; exactly coplanar overlaps have measure zero for relaxed sheets
and are not reported). Broad phase: a :class:`scipy.spatial.cKDTree` over the triangle
centroids finds the pairs whose centroids are closer than twice the largest
centroid-to-corner distance (no other pair can touch). Narrow phase: the Moller-Trumbore
segment-triangle test for the 3 + 3 edges of every candidate pair, vectorised over pairs.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["intersecting_pairs", "self_intersects"]


def _segment_hits(p, q, a, b, c, eps=1e-12):
    """True where segment p-q crosses triangle (a, b, c); all arrays shape (n, 3)."""
    d = q - p
    e1, e2 = b - a, c - a
    h = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, h)
    ok = np.abs(det) > eps * np.linalg.norm(d, axis=1) * np.linalg.norm(e1, axis=1) \
        * np.linalg.norm(e2, axis=1)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = p - a
    u = inv * np.einsum("ij,ij->i", s, h)
    qv = np.cross(s, e1)
    v = inv * np.einsum("ij,ij->i", d, qv)
    t = inv * np.einsum("ij,ij->i", e2, qv)
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1)


def intersecting_pairs(x, triangles):
    """Pairs of triangles that share no node and intersect.

    Parameters
    ----------
    x : array_like, shape (N, 3)
        Node positions.
    triangles : array_like of int, shape (T, 3)

    Returns
    -------
    ndarray of int, shape (n, 2)
        Triangle indices ``(s, t)`` with ``s < t``.

    Examples
    --------
    >>> x = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0],              # flat triangle
    ...               [0.5, 0.5, -1], [0.5, 0.5, 1], [3, 3, 0]], float)  # one piercing it
    >>> intersecting_pairs(x, [[0, 1, 2], [3, 4, 5]]).tolist()
    [[0, 1]]
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(tri) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    corners = x[tri]                                     # (T, 3, 3)
    centre = corners.mean(axis=1)
    reach = float(np.max(np.linalg.norm(corners - centre[:, None], axis=2)))
    cand = cKDTree(centre).query_pairs(2.0 * reach * (1 + 1e-9), output_type="ndarray")
    if not len(cand):
        return np.zeros((0, 2), dtype=np.int64)
    ts, tt = tri[cand[:, 0]], tri[cand[:, 1]]
    shared = np.any(ts[:, :, None] == tt[:, None, :], axis=(1, 2))
    cand = cand[~shared]
    A, B = corners[cand[:, 0]], corners[cand[:, 1]]
    hit = np.zeros(len(cand), dtype=bool)
    for P, Q in ((A, B), (B, A)):  # edges of P against triangle Q: 3 + 3 fixed tests
        for i, j in ((0, 1), (1, 2), (2, 0)):
            hit |= _segment_hits(P[:, i], P[:, j], Q[:, 0], Q[:, 1], Q[:, 2])
    return np.sort(cand[hit], axis=1)


def self_intersects(x, triangles):
    """True when two triangles sharing no node intersect (see :func:`intersecting_pairs`)."""
    return bool(len(intersecting_pairs(x, triangles)))
