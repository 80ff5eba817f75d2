"""A scene's parts for Python users: the protocols' build kit for any scene.

The functions of :mod:`springfem.protocols.base` take a resolved scene only; these take a
TOML path, a plain dict or a resolved scene, resolve it once with
:func:`~springfem.scene.schema.load_scene`, and hand the parts back.

Examples
--------
>>> relax_options({"solver": {"method": "flow", "maxiter": 50}})["maxiter"]
50
>>> build_lattice({"lattice": {"type": "equilateral", "rows": 3, "cols": 4}}).n_nodes
12
"""

from __future__ import annotations

import functools

from springfem.protocols import base
from springfem.scene.schema import load_scene

__all__ = ["build", "build_lattice", "relax_options", "bending_options", "constraints"]


def _resolving(function):
    """``function`` of the build kit, taking any scene (resolved first)."""

    @functools.wraps(function)
    def wrapper(scene, *args, **kwargs):
        return function(load_scene(scene), *args, **kwargs)

    wrapper.__doc__ = (function.__doc__ or "") + (
        "\n    The scene may be a TOML path, a plain dict or a resolved scene.\n")
    return wrapper


build = _resolving(base.build)
build_lattice = _resolving(base.build_lattice)
relax_options = _resolving(base.relax_options)
bending_options = _resolving(base.bending_options)
constraints = _resolving(base.constraints)
