"""Measures of sheets and states: geometry, node classes, self-intersection, modes, periodic cells.

- :mod:`~springfem.analysis.geometry`: curvature, dihedral angles, rigid alignment, areas;
- :mod:`~springfem.analysis.perimeter`: corners, boundary and interior node classes;
- :mod:`~springfem.analysis.intersection`: whether a sheet passes through itself;
- :mod:`~springfem.analysis.modes`: floppy modes, floppiness, states of self-stress;
- :mod:`~springfem.analysis.eigenmodes`: the k lowest modes of a state (eigenvalues, shapes,
  frequencies with node masses, rigid and floppy counts, gap);
- :mod:`~springfem.analysis.periodic`: a periodic cell's energy, relaxation and linear
  response (elastic constants).
"""

from springfem.analysis import eigenmodes, geometry, intersection, modes, perimeter, periodic

__all__ = ["eigenmodes", "geometry", "intersection", "modes", "perimeter", "periodic"]
