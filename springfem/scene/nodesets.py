"""Node sets in scenes: a list of indices, or a name or a region the lattice resolves.

``fixed = "boundary"`` instead of the rim's indices listed by hand. The forms:

- a list of node indices, ``[0, 5, 7]``;
- ``"boundary"``: every node on an edge of a single triangle;
- ``"corners"``: the four corners of the sheet (:func:`springfem.lattices.regions.corner_nodes`);
- ``{box = [xmin, xmax, ymin, ymax]}``: the nodes in that rectangle of the plane;
- ``{circle = [x, y, r]}``: the nodes within ``r`` of the point ``(x, y)``.

Regions are in x and y of the lattice's own points (the flat sheet of a builder, the
points of a mesh file), edges included. The resolved scene holds the sorted indices.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from springfem.lattices import regions
from springfem.protocols.checks import SceneError, is_real, node_list, show, suggest

__all__ = ["node_set", "SET_NAMES", "REGIONS"]

#: Named sets.
SET_NAMES = ("boundary", "corners")
#: Regions: their key and the numbers they take.
REGIONS = {"box": "[xmin, xmax, ymin, ymax]", "circle": "[x, y, r]"}


def node_set(key, v, n, lattice_of, allow_all=False):
    """The node indices ``v`` names: a list, a named set or a region.

    Parameters
    ----------
    key : str
        The key as shown to the user, ``"[constraints] fixed"``.
    v : list, str or mapping
        The value in the scene.
    n : int
        Number of nodes.
    lattice_of : callable
        ``lattice_of(key)`` returns the scene's lattice (built when first asked), or raises
        SceneError naming ``key`` when it has no named sets.
    allow_all : bool
        Accept ``"all"`` (returned as it is).

    Returns
    -------
    list of int or "all"
    """
    if isinstance(v, str) and not (allow_all and v == "all"):
        names = SET_NAMES + (("all",) if allow_all else ())
        if v not in names:
            raise SceneError(key, f"expected a list of node indices, one of "
                                  f"{', '.join(map(repr, names))}, or a region "
                                  f"{{box = {REGIONS['box']}}} or {{circle = "
                                  f"{REGIONS['circle']}}}; got {show(v)}{suggest(v, names)}")
        lat = lattice_of(key)
        nodes = (np.flatnonzero(lat.boundary_nodes()) if v == "boundary"
                 else regions.corner_nodes(lat))
        return nodes.tolist()
    if isinstance(v, Mapping):
        return _region(key, v, lattice_of)
    return node_list(key, v, n, allow_all=allow_all)


def _region(key, v, lattice_of):
    shapes = [k for k in v if k in REGIONS]
    if len(v) != 1 or len(shapes) != 1:
        other = [k for k in v if k not in REGIONS]
        hint = suggest(other[0], REGIONS) if other else ""
        raise SceneError(key, f"a region is a table of one key, {{box = {REGIONS['box']}}} or "
                              f"{{circle = {REGIONS['circle']}}}; got {show(dict(v))}{hint}")
    shape = shapes[0]
    where = f"{key}.{shape}"
    numbers = v[shape]
    size = 4 if shape == "box" else 3
    if (not isinstance(numbers, list | tuple) or len(numbers) != size
            or not all(is_real(c) and math.isfinite(c) for c in numbers)):
        raise SceneError(where, f"expected {REGIONS[shape]} ({size} finite numbers), "
                                f"got {show(numbers)}")
    numbers = [float(c) for c in numbers]
    if shape == "box" and not (numbers[0] <= numbers[1] and numbers[2] <= numbers[3]):
        raise SceneError(where, f"expected xmin <= xmax and ymin <= ymax, got {show(numbers)}")
    if shape == "circle" and numbers[2] <= 0:
        raise SceneError(where, f"the radius must be > 0, got {numbers[2]:g}")
    lat = lattice_of(key)
    if shape == "box":
        nodes = regions.box_nodes(lat.points, numbers, lat.a)
    else:
        nodes = regions.circle_nodes(lat.points, numbers[:2], numbers[2], lat.a)
    if not len(nodes):
        lo, hi = lat.points[:, :2].min(axis=0), lat.points[:, :2].max(axis=0)
        raise SceneError(where, f"holds no node: the lattice's points span x in "
                                f"[{lo[0]:.6g}, {hi[0]:.6g}], y in [{lo[1]:.6g}, {hi[1]:.6g}]")
    return nodes.tolist()
