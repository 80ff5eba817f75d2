"""Contact: a smooth short-range repulsion between non-bonded nodes, so a sheet cannot pass
through itself.

Every pair of nodes closer than the range ``r_c`` that is not joined by a spring and does
not share a triangle repels with

    E(r) = k_c (r_c - r)^3 / (3 r_c)      for r < r_c, and 0 beyond,

r the pair's distance. E, E' = -k_c (r_c - r)^2 / r_c and E'' = 2 k_c (r_c - r) / r_c all
vanish at r_c, so the energy is C2 (the Hessian is continuous, as Newton wants) and the
largest force, at contact, is k_c r_c. The pairs are found anew at every evaluation with
:class:`scipy.spatial.cKDTree` (``query_pairs``); the model keeps the union of all pairs
ever found as one term (pairs further than ``r_c`` contribute exactly zero), so the Hessian's
sparsity pattern only grows, and only when a new pair comes into range; the model then
rebuilds its assembly pattern, and the solvers' factorisations redo their symbolic analysis
(they compare patterns).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from springfem.elements import DegenerateElementError

__all__ = ["Contact", "pair_energy", "contact_kernel"]


def pair_energy(r, r_c, k_c):
    """Closed form of one pair's energy ``k_c (r_c - r)^3 / (3 r_c)`` for r < r_c, else 0.

    Parameters
    ----------
    r : float or ndarray
        Pair distances (units of a).
    r_c, k_c : float
        Range (units of a) and stiffness (units of k).

    Examples
    --------
    >>> float(pair_energy(0.0, 0.5, 1.0)), float(pair_energy(0.6, 0.5, 1.0))
    (0.08333333333333333, 0.0)
    """
    r = np.asarray(r, dtype=float)
    return np.where(r < r_c, k_c * np.clip(r_c - r, 0.0, None) ** 3 / (3.0 * r_c), 0.0)


def contact_kernel(x, k_c, *, r_c, order):
    """Energy, gradient and Hessian of contact pairs.

    Parameters
    ----------
    x : ndarray, shape (n, 2, 3)
        Positions of the two nodes of each pair.
    k_c : float or ndarray of shape (n,)
        Stiffness (units of k).
    r_c : float
        Range (units of a).
    order : {0, 1, 2}

    Returns
    -------
    e : ndarray, shape (n,)
    g : ndarray, shape (n, 6) or None
    H : ndarray, shape (n, 6, 6) or None

    Raises
    ------
    DegenerateElementError
        For a pair in range at exactly the same position (no direction to push along).
    """
    d = x[:, 1, :] - x[:, 0, :]
    r = np.linalg.norm(d, axis=1)
    s = np.clip(r_c - r, 0.0, None)           # overlap, 0 out of range
    k = np.broadcast_to(np.asarray(k_c, dtype=float), r.shape)
    e = k * s**3 / (3.0 * r_c)
    if order < 1:
        return e, None, None
    inside = s > 0
    if np.any(inside & (r == 0)):
        raise DegenerateElementError(np.flatnonzero(inside & (r == 0)), "coincident nodes")
    u = np.zeros_like(d)
    u[inside] = d[inside] / r[inside, None]
    de = -k * s**2 / r_c                       # dE/dr
    gb = de[:, None] * u                       # gradient with respect to the second node
    g = np.concatenate([-gb, gb], axis=1)
    if order < 2:
        return e, g, None
    d2e = 2.0 * k * s / r_c
    ratio = np.zeros_like(r)
    ratio[inside] = de[inside] / r[inside]     # E' / r, the transverse stiffness
    uu = u[:, :, None] * u[:, None, :]
    K = d2e[:, None, None] * uu + ratio[:, None, None] * (np.eye(3) - uu) * inside[:, None, None]
    H = np.empty((len(r), 6, 6))
    H[:, :3, :3] = K
    H[:, 3:, 3:] = K
    H[:, :3, 3:] = -K
    H[:, 3:, :3] = -K
    return e, g, H


class Contact:
    """Which node pairs may touch, and the parameters of their repulsion.

    Parameters
    ----------
    lattice : springfem.lattices.Lattice
        Pairs joined by one of its springs (edge springs included) or sharing one of its
        triangles never interact.
    range : float
        ``r_c``, units of the lattice spacing a (default 0.5).
    stiffness : float
        ``k_c``, units of the mean stiffness k of the mesh-edge springs (default 1).

    Examples
    --------
    >>> import springfem
    >>> lat = springfem.lattices.equilateral(3, 3)
    >>> c = Contact(lat)
    >>> len(c.pairs(lat.points))  # a flat sheet: no non-bonded pair within 0.5 a
    0
    """

    def __init__(self, lattice, range=0.5, stiffness=1.0):  # noqa: A002 - the scene key
        for name, v in (("range", range), ("stiffness", stiffness)):
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"contact {name} must be finite and > 0, got {v!r}")
        self.n_nodes = lattice.n_nodes
        k = lattice.stiffness[lattice.spring_kind == 0]  # mesh edges, as the hinges' k
        self.r_c = float(range) * lattice.a
        self.k_c = float(stiffness) * (float(np.mean(k)) if len(k) else 1.0)
        tri = np.asarray(lattice.triangles, dtype=np.int64)
        pairs = [np.asarray(lattice.springs, dtype=np.int64).reshape(-1, 2)]
        if len(tri):
            pairs += [tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]]
        self._excluded = np.unique(self._keys(np.concatenate(pairs)))

    def _keys(self, pairs):
        p = np.sort(pairs, axis=1)
        return p[:, 0] * self.n_nodes + p[:, 1]

    def pairs(self, x):
        """Non-bonded pairs closer than ``r_c`` at positions ``x`` (N, 3): (n, 2), i < j."""
        found = cKDTree(np.asarray(x, dtype=float).reshape(-1, 3)).query_pairs(
            self.r_c, output_type="ndarray").astype(np.int64)
        if not len(found):
            return found.reshape(0, 2)
        keys = self._keys(found)
        keep = ~np.isin(keys, self._excluded, assume_unique=False)
        return np.sort(found[keep], axis=1)

    def keys(self, pairs):
        """Sorted unique keys ``i N + j`` of pairs (n, 2)."""
        return np.unique(self._keys(pairs))

    def __repr__(self):
        return f"Contact(r_c={self.r_c:g}, k_c={self.k_c:g})"
