"""Shaping: relax flat, wrap onto a goal cylinder, relax, and measure the error eta.

MODEL.md section 4: relax a sheet from flat plus a tiny seeded out-of-plane noise; fit its
mid-plane and measure its projected area per node A_r; place the nodes on the regular
lattice with the same area per node, wrapped isometrically onto a cylinder whose generator
is the x axis and which subtends ``angle``; relax; compare the row-averaged (y, z) profiles
of the shaped and the flat relaxed sheet with the goal arc (:func:`springfem.geometry.eta`).

When edge springs are asked for, their rest lengths are the lengths in the sheet relaxed
without them (MODEL.md section 2): that relaxed sheet is then also the relaxed flat sheet
of the full model, since the edge springs add no force there.
"""

from __future__ import annotations

import time

import numpy as np

from springfem import geometry
from springfem.lattices import with_edge_springs
from springfem.model import Model
from springfem.relax import relax

__all__ = ["flat_start", "relaxed_flat", "wrapped_start", "shape"]


def flat_start(lattice, noise=1e-3, seed=0):
    """The lattice's points plus seeded out-of-plane noise of rms ``noise * a``, shape (N, 3)."""
    if not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be finite and >= 0, got {noise!r}")
    rng = np.random.default_rng(seed)
    x = np.array(lattice.points, dtype=float)
    x[:, 2] += noise * lattice.a * rng.standard_normal(lattice.n_nodes)
    return x


def relaxed_flat(lattice, *, bending="paper", C=None, k_theta=None, edge_springs=0.0,
                 noise=1e-3, seed=0, relax_options=None):
    """Relax the sheet from flat plus noise, adding edge springs relaxed in that state.

    Returns
    -------
    lattice : Lattice
        The input lattice, with edge springs when ``edge_springs > 0``.
    model : Model
    result : RelaxResult
        The relaxation of the flat sheet (its ``x`` is the relaxed flat state). With edge
        springs, ``result.reference`` is the relaxation without them (whose end they are
        relaxed in) and ``result.nit`` counts both.
    """
    opts = dict(relax_options or {})
    model = Model(lattice, bending=bending, C=C, k_theta=k_theta)
    res = relax(model, flat_start(lattice, noise, seed), **opts)
    if edge_springs and edge_springs > 0:
        lattice = with_edge_springs(lattice, ratio=edge_springs, reference=res.x)
        model = Model(lattice, bending=bending, C=C, k_theta=k_theta)
        ref = res
        res = relax(model, ref.x, **opts)
        res.update(reference=ref, nit=ref.nit + res.nit, nfactor=ref.nfactor + res.nfactor)
    return lattice, model, res


def wrapped_start(lattice, x_flat, angle):
    """Regular lattice with the relaxed sheet's projected area per node, wrapped on a cylinder.

    Parameters
    ----------
    lattice : Lattice
        Its ``points`` are the regular flat reference (z = 0).
    x_flat : ndarray, shape (N, 3)
        The relaxed flat sheet, whose mid-plane projected area per node is matched.
    angle : float
        Angle subtended by the cylinder (rad), in (0, 2 pi].

    Returns
    -------
    x : ndarray, shape (N, 3)
    R : float
        Radius of the goal cylinder (units of length).
    """
    if not 0 < angle <= 2 * np.pi:
        raise ValueError(f"angle must lie in (0, 2 pi], got {angle!r}")
    A_r = geometry.area_per_node(x_flat, lattice.triangles)
    A_0 = geometry.area_per_node(lattice.points, lattice.triangles, normal=np.array([0, 0, 1.0]))
    s = np.sqrt(A_r / A_0)
    return geometry.wrap_on_cylinder(s * lattice.points[:, :2], angle)


def shape(lattice, *, angle=1.5 * np.pi, bending="paper", C=None, k_theta=None,
          edge_springs=0.0, noise=1e-3, seed=0, method="flow", **relax_options):
    """Run the shaping protocol on a cylinder and return eta with the relaxed states.

    Parameters
    ----------
    lattice : Lattice
        A builder lattice (its point data must hold the ``row`` index of each node).
    angle : float
        Angle subtended by the goal cylinder (rad).
    bending : {None, "paper", "dihedral"}
    C : float, optional
        Paper-hinge constant (default k a^2 / 3000).
    k_theta : float, optional
        Dihedral-hinge stiffness (default 1e-3 k a^2).
    edge_springs : float
        Stiffness ratio of the extra edge springs (0: none).
    noise, seed : float, int
        Out-of-plane noise (units of a) and seed of the flat start.
    method : str
        Minimiser for both relaxations (default the physical gradient flow).
    **relax_options
        Passed to :func:`springfem.relax` (backend, gtol, maxiter, ...).

    Returns
    -------
    dict
        ``eta``, ``energy`` (shaped), ``energy_flat``, ``nit`` (both relaxations),
        ``converged``, ``R``, ``lattice`` (with edge springs), ``model``, ``x_flat``,
        ``x_start``, ``x`` (shaped relaxed), ``flat`` and ``shaped`` (RelaxResults),
        ``Z``, ``Z0``, ``time_s``.
    """
    if "row" not in lattice.point_data:
        raise ValueError("shape needs a lattice with 'row' point data (a builder lattice)")
    t0 = time.perf_counter()
    opts = dict(relax_options, method=method)
    lattice, model, flat = relaxed_flat(lattice, bending=bending, C=C, k_theta=k_theta,
                                        edge_springs=edge_springs, noise=noise, seed=seed,
                                        relax_options=opts)
    x_start, R = wrapped_start(lattice, flat.x, angle)
    shaped = relax(model, x_start, **opts)
    rows = np.asarray(lattice.point_data["row"])
    m = geometry.eta(shaped.x, flat.x, rows, R, angle)
    return {
        "eta": float(m["eta"]), "energy": shaped.energy, "energy_flat": flat.energy,
        "nit": int(flat.nit + shaped.nit), "converged": bool(flat.converged and shaped.converged),
        "grad_norm": shaped.grad_norm, "R": float(R), "lattice": lattice, "model": model,
        "x_flat": flat.x, "x_start": x_start, "x": shaped.x, "flat": flat, "shaped": shaped,
        "Z": m["Z"], "Z0": m["Z0"], "time_s": time.perf_counter() - t0,
    }
