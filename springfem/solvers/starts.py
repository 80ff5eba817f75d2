"""Starting states of a sheet: the flat lattice plus seeded noise, and that sheet relaxed.

Every protocol begins from one of these (docs/model.md): the lattice's own points with a tiny
seeded out-of-plane noise, so that a sheet that would buckle is not held flat by symmetry,
and the sheet relaxed from there (with edge springs, if asked for, relaxed in that state).
"""

from __future__ import annotations

import numpy as np

from springfem.energy.model import Model
from springfem.lattices import with_edge_springs
from springfem.solvers.relaxation import relax
from springfem.solvers.result import sum_counts

__all__ = ["flat_start", "relaxed_flat"]


def flat_start(lattice, noise=1e-3, seed=0):
    """The lattice's points plus seeded out-of-plane noise.

    Parameters
    ----------
    lattice : Lattice
        Its ``points`` (N, 3) are the flat reference.
    noise : float
        Root-mean-square height of the noise, in units of the lattice spacing ``a``; >= 0.
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    ndarray, shape (N, 3)
        ``lattice.points`` with ``noise * a * n_i`` added to each z, ``n_i`` standard normal.

    Examples
    --------
    >>> from springfem.lattices import equilateral
    >>> lat = equilateral(3, 3)
    >>> x = flat_start(lat, noise=0.0)
    >>> bool((x == lat.points).all()), flat_start(lat).shape
    (True, (9, 3))
    """
    if not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be finite and >= 0, got {noise!r}")
    rng = np.random.default_rng(seed)
    x = np.array(lattice.points, dtype=float)
    x[:, 2] += noise * lattice.a * rng.standard_normal(lattice.n_nodes)
    return x


def relaxed_flat(lattice, *, bending="paper", C=None, k_theta=None, edge_springs=0.0,
                 noise=1e-3, seed=0, relax_options=None):
    """Relax the sheet from flat plus noise, adding edge springs relaxed in that state.

    Parameters
    ----------
    lattice : Lattice
    bending : {None, "paper", "dihedral"}
        Hinge model of :class:`springfem.Model`.
    C, k_theta : float, optional
        Paper-hinge constant and dihedral stiffness (defaults of :class:`springfem.Model`).
    edge_springs : float
        Stiffness ratio of the extra edge springs (0: none); their rest lengths are the
        lengths in the sheet relaxed without them.
    noise, seed : float, int
        Of the start, :func:`flat_start`.
    relax_options : dict, optional
        Keyword arguments of :func:`springfem.relax` for every relaxation.

    Returns
    -------
    lattice : Lattice
        The input lattice, with edge springs when ``edge_springs > 0``.
    model : Model
    result : RelaxResult
        The relaxation of the flat sheet (its ``x`` is the relaxed flat state). With edge
        springs, ``result.reference`` is the relaxation without them (whose end they are
        relaxed in) and its counts (``nit``, ``nfactor``, ``nfev``, ...,
        :data:`springfem.solvers.result.COUNTS`) are those of both relaxations.
    """
    opts = dict(relax_options or {})
    model = Model(lattice, bending=bending, C=C, k_theta=k_theta)
    res = relax(model, flat_start(lattice, noise, seed), **opts)
    if edge_springs and edge_springs > 0:
        lattice = with_edge_springs(lattice, ratio=edge_springs, reference=res.x)
        model = Model(lattice, bending=bending, C=C, k_theta=k_theta)
        ref = res
        res = relax(model, ref.x, **opts)
        res.update(reference=ref, **sum_counts(ref, res))
    return lattice, model, res
