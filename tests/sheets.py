"""Relaxed sheets shared by the floppy-mode and spectrum tests."""

from functools import lru_cache

import springfem
from springfem import lattices
from springfem.solvers.starts import flat_start


@lru_cache
def relaxed(kind, rows, noise, seed=0):
    """A free springs-only sheet relaxed from flat + noise to gtol 1e-12: (lattice, x)."""
    lat = (lattices.random(rows, rows, seed=1) if kind == "random"
           else lattices.puckered(rows, rows))
    res = springfem.relax(springfem.Model(lat), flat_start(lat, noise, seed), gtol=1e-12)
    assert res.converged, res.message
    return lat, res.x
