"""External potentials and loads as ordinary energy terms over single nodes.

Each builder returns a :class:`springfem.energy.assembly.Term` to pass to ``Model(...,
terms=[...])``. Kernels receive node positions of shape (n, 1, 3) and return per-node energy (n,),
gradient (n, 3) and Hessian (n, 3, 3).
"""

from __future__ import annotations

import numpy as np

from springfem.energy.assembly import Term
from springfem.energy.constraints import unit_vector as _unit

__all__ = ["radial", "wall", "point_forces"]


def _nodes(nodes, name):
    nodes = np.atleast_1d(np.asarray(nodes, dtype=np.int64))
    if nodes.ndim != 1:
        raise ValueError(f"{name}: nodes must be a 1-D list of node indices")
    return nodes[:, None]


def _radial_kernel(x, strength, *, point, axis, radius, order):
    d = x[:, 0, :] - point
    d = d - (d @ axis)[:, None] * axis          # component perpendicular to the axis
    r = np.linalg.norm(d, axis=1)
    s = np.broadcast_to(strength, r.shape)
    P = np.eye(3) - np.outer(axis, axis)
    if radius == 0.0:
        # 1/2 s r^2: smooth everywhere, Hessian s (I - a a^T).
        g = s[:, None] * d if order >= 1 else None
        H = s[:, None, None] * P if order >= 2 else None
        return 0.5 * s * r**2, g, H
    if np.any(r == 0):
        raise ValueError("radial potential with radius > 0 is undefined on its axis")
    u = d / r[:, None]
    e = 0.5 * s * (r - radius) ** 2
    g = (s * (r - radius))[:, None] * u if order >= 1 else None
    H = None
    if order >= 2:
        uu = u[:, :, None] * u[:, None, :]
        H = s[:, None, None] * (uu + (1 - radius / r)[:, None, None] * (P - uu))
    return e, g, H


def radial(nodes, strength, *, point=(0.0, 0.0, 0.0), axis=(1.0, 0.0, 0.0), radius=0.0):
    """Radial potential pulling nodes towards a cylinder of given radius around an axis.

    ``E = 1/2 s (r - radius)^2`` per node, r the distance to the axis. With ``radius = 0``
    (default) it is a harmonic pull onto the axis, ``1/2 s r^2``, which squeezes a shaped
    cylinder inwards with a strength ``s`` (units of k).

    Parameters
    ----------
    nodes : array_like of int, shape (n,)
        Nodes the potential acts on.
    strength : float or array_like of shape (n,)
        Stiffness s >= 0 (units of k).
    point, axis : array_like, shape (3,)
        A point on the axis and its direction.
    radius : float
        Target radius (units of a).
    """
    nodes = _nodes(nodes, "radial")
    s = np.asarray(strength, dtype=float)
    if np.any(s < 0) or not np.all(np.isfinite(s)):
        raise ValueError("radial: strength must be finite and >= 0")
    return Term("radial potential", nodes, _radial_kernel, (s,),
                {"point": np.asarray(point, dtype=float), "axis": _unit(axis, "axis"),
                 "radius": float(radius)})


def _wall_kernel(x, strength, *, point, normal, order):
    h = (x[:, 0, :] - point) @ normal
    pen = np.minimum(h, 0.0)
    e = 0.5 * strength * pen**2
    g = (strength * pen)[:, None] * normal if order >= 1 else None
    H = None
    if order >= 2:
        active = (h < 0) * np.broadcast_to(strength, h.shape)
        H = active[:, None, None] * np.outer(normal, normal)[None]
    return e, g, H


def wall(nodes, strength, *, point=(0.0, 0.0, 0.0), normal=(0.0, 0.0, 1.0)):
    """Planar wall: penalty ``1/2 s min(0, (x - p) . n)^2`` keeps nodes on the side n points to.

    Parameters
    ----------
    nodes : array_like of int, shape (n,)
    strength : float
        Penalty stiffness s > 0 (units of k).
    point, normal : array_like, shape (3,)
        A point of the wall and its normal (towards the allowed side).
    """
    nodes = _nodes(nodes, "wall")
    if not np.isfinite(strength) or strength <= 0:
        raise ValueError("wall: strength must be finite and > 0")
    return Term("wall", nodes, _wall_kernel, (float(strength),),
                {"point": np.asarray(point, dtype=float), "normal": _unit(normal, "normal")})


def _force_kernel(x, f, *, order):
    f = f.reshape(-1, 3)
    e = -np.einsum("ij,ij->i", x[:, 0, :], f)
    return e, (-f if order >= 1 else None), None


def point_forces(nodes, forces):
    """Constant point forces: ``E = -sum f_i . x_i`` (units of k a per force component).

    Parameters
    ----------
    nodes : array_like of int, shape (n,)
    forces : array_like, shape (n, 3) or (3,)
        Force on each node (broadcast if one vector is given).
    """
    nodes = _nodes(nodes, "point_forces")
    f = np.broadcast_to(np.asarray(forces, dtype=float), (len(nodes), 3))
    if not np.all(np.isfinite(f)):
        raise ValueError("point_forces: forces must be finite")
    return Term("point forces", nodes, _force_kernel, (f.reshape(len(nodes), 3),), hessian=False)
