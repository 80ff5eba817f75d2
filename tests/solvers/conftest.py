"""Fixtures of the solver tests."""

import pytest

import springfem
from springfem.solvers.starts import flat_start


@pytest.fixture(scope="module")
def sheet():
    """A random 8 x 8 sheet with edge springs and paper bending, flat plus 1e-3 a noise:
    (lattice, model, start)."""
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(8, 8, seed=0))
    return lat, springfem.Model(lat, bending="paper"), flat_start(lat, 1e-3, seed=0)
