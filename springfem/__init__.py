"""springfem: sparse mechanics of spring lattices.

Lattices of bars and hinges embedded in 3-D (:mod:`springfem.lattices`), their energy
assembled sparse (:class:`Model`, :mod:`springfem.energy`), relaxed by trust-region Newton
with sparse Cholesky or by the implicit gradient flow (:func:`relax`,
:mod:`springfem.solvers`), measured (:mod:`springfem.analysis`), driven through protocols
and scenes (:mod:`springfem.protocols`, :mod:`springfem.scene`), run as sweeps
(:mod:`springfem.runs`) and written for ParaView (:mod:`springfem.io`).

The packages are layers, each importing only from those below it: ``lattices``,
``elements`` -> ``energy`` -> ``io`` -> ``solvers`` -> ``analysis`` -> ``protocols`` ->
``scene`` -> ``runs`` -> ``bench``, ``reproduce`` -> ``commands``.
"""

import importlib as _importlib

from springfem import lattices
from springfem.energy.constraints import Constraints
from springfem.energy.model import Model
from springfem.solvers import METHODS, relax
from springfem.version import __version__

__all__ = ["lattices", "Model", "relax", "Constraints", "METHODS", "__version__"]

# What ``springfem.NAME`` imports on first use, so that ``import springfem`` stays light and
# ``springfem.io.write_vtu(...)`` works without an explicit ``import springfem.io``: the
# packages, and the modules users reach as ``springfem.starts``, ``springfem.geometry``, ...
_LAZY = {
    "analysis": "springfem.analysis", "elements": "springfem.elements",
    "energy": "springfem.energy", "io": "springfem.io", "protocols": "springfem.protocols",
    "runs": "springfem.runs", "scene": "springfem.scene", "solvers": "springfem.solvers",
    "cells": "springfem.lattices.cells", "constraints": "springfem.energy.constraints",
    "potentials": "springfem.energy.potentials", "terms": "springfem.energy.terms",
    "linalg": "springfem.solvers.linalg", "starts": "springfem.solvers.starts",
    "geometry": "springfem.analysis.geometry", "modes": "springfem.analysis.modes",
    "periodic": "springfem.analysis.periodic", "ensemble": "springfem.runs.ensemble",
}


def __getattr__(name):
    if name in _LAZY:
        return _importlib.import_module(_LAZY[name])
    raise AttributeError(f"module 'springfem' has no attribute {name!r}")
