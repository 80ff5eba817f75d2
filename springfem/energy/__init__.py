"""The energy of a lattice: terms assembled sparse into a model, and the constrained problem.

Lowest first:

- :mod:`~springfem.energy.assembly`: the sparse global energy, gradient and Hessian of
  element terms from batched kernels, the pattern computed once per topology;
- :mod:`~springfem.energy.terms`: the bar and hinge terms of a sheet, with the hinge
  defaults (:data:`~springfem.energy.terms.C_DEFAULT`, ...);
- :mod:`~springfem.energy.contact`: short-range repulsion between non-bonded nodes;
- :mod:`~springfem.energy.constraints`: :class:`Constraints`, the declared node constraints;
- :mod:`~springfem.energy.potentials`: external potentials and loads as terms;
- :mod:`~springfem.energy.model`: :class:`Model`, a lattice's energy;
- :mod:`~springfem.energy.problem`: :class:`Problem`, a model restricted by its
  constraints, what the solvers minimise.
"""

from springfem.energy.constraints import Constraints
from springfem.energy.model import Model
from springfem.energy.problem import Problem

__all__ = ["Model", "Constraints", "Problem"]
