"""Triangular spring lattices: the :class:`Lattice` container, its builders and mesh I/O.

A lattice is a triangle mesh (nodes and consistently oriented triangles) plus a list of
springs (node pairs with rest length and stiffness). Everything public is re-exported here;
the submodules, lowest first:

- :mod:`~springfem.lattices.topology`: half-edge table of a triangle list and
  :func:`boundary_nodes`, the one boundary routine of springfem;
- :mod:`~springfem.lattices.validation`: input checks and :class:`LatticeWarning`;
- :mod:`~springfem.lattices.lattice`: the :class:`Lattice` container, the spring kinds
  :data:`MESH_EDGE` and :data:`EDGE_SPRING`, :func:`spring_lengths`;
- :mod:`~springfem.lattices.grids`: the patch builders :func:`equilateral`, :func:`random`,
  :func:`puckered`, :func:`puckered_symmetric`, :func:`puckered_equal`,
  :func:`puckered_scaled` (lower or higher pyramids), the puckered rules :func:`colour` and
  :func:`puckered_rest`, and :func:`apex_rims`;
- :mod:`~springfem.lattices.superlattices`: :func:`hierarchical`, frustration superposed on
  coarser superlattices;
- :mod:`~springfem.lattices.folds`: :func:`fold_lines`, lines of weak hinges or springs;
- :mod:`~springfem.lattices.mesh`: :func:`from_mesh`, lattices from mesh files;
- :mod:`~springfem.lattices.edges`: :func:`with_edge_springs`, extra springs at the boundary.

Examples
--------
>>> lat = equilateral(4, 5)
>>> lat.n_nodes, lat.n_springs, lat.n_triangles, len(lat.hinges())
(20, 43, 24, 29)
>>> int(lat.boundary_nodes().sum())
14
"""

from .edges import with_edge_springs
from .folds import FoldLines, fold_lines, pattern_lines
from .grids import (
    SQRT3,
    apex_rims,
    colour,
    equilateral,
    puckered,
    puckered_equal,
    puckered_rest,
    puckered_scaled,
    puckered_symmetric,
    random,
)
from .lattice import EDGE_SPRING, MESH_EDGE, Lattice, spring_lengths
from .mesh import from_mesh
from .superlattices import hierarchical, superlattice_factor
from .topology import boundary_nodes
from .validation import LatticeWarning

__all__ = [
    "Lattice",
    "LatticeWarning",
    "MESH_EDGE",
    "EDGE_SPRING",
    "SQRT3",
    "equilateral",
    "random",
    "puckered",
    "puckered_symmetric",
    "puckered_equal",
    "puckered_scaled",
    "apex_rims",
    "hierarchical",
    "superlattice_factor",
    "fold_lines",
    "pattern_lines",
    "FoldLines",
    "colour",
    "puckered_rest",
    "from_mesh",
    "with_edge_springs",
    "spring_lengths",
    "boundary_nodes",
]
