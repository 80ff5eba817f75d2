"""springfem: sparse mechanics of spring lattices.

Lattices of bars and hinges embedded in 3-D (:mod:`springfem.lattices`), their energy
assembled sparse (:class:`Model`), relaxed by trust-region Newton with sparse Cholesky or by
the implicit gradient flow (:func:`relax`), and written for ParaView (:mod:`springfem.io`).
"""

from springfem import lattices
from springfem.constraints import Constraints
from springfem.model import Model
from springfem.relax import METHODS, relax

__version__ = "0.1.0"

__all__ = ["lattices", "Model", "relax", "Constraints", "METHODS", "__version__"]

# Subpackages and modules that ``springfem.NAME`` imports on first use, so that
# ``import springfem`` stays light and ``springfem.io.write_vtu(...)`` works without an
# explicit ``import springfem.io``.
_LAZY = ("cells", "constraints", "elements", "ensemble", "geometry", "io", "linalg", "modes",
         "periodic", "potentials", "protocols", "scene", "starts", "terms")


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"springfem.{name}")
    raise AttributeError(f"module 'springfem' has no attribute {name!r}")
