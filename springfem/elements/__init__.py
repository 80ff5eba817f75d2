"""Element kernels: energies, gradients and Hessians over batches of elements.

Each family lives in its own module and is a set of pure functions of arrays shaped
``(n_elem, nodes_per_elem, 3)``:

- :mod:`springfem.elements.bars`: Hookean springs, 2 nodes per element.
- :mod:`springfem.elements.hinges`: pairs of triangles sharing an edge, 4 nodes per element
  (the bending form of the reference study and the standard dihedral hinge).

Kernels never loop over elements in Python and know nothing of meshes, assembly or solvers.
A geometrically degenerate element (zero-length bar, zero-area triangle, non-finite
coordinates) raises :class:`DegenerateElementError` instead of returning NaN.
"""

from springfem.elements import bars, hinges
from springfem.elements._batch import DegenerateElementError

__all__ = ["DegenerateElementError", "bars", "hinges"]
