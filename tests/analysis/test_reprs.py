"""Short reprs of the plain-data results: a few lines with the counts and shapes."""

import numpy as np

import springfem
from springfem import Constraints, lattices
from springfem.analysis.modes import floppy_modes


def test_floppy_result_repr_is_one_line_with_its_counts():
    lat = lattices.equilateral(4, 4)  # 16 nodes, 33 springs, no bending
    r = floppy_modes(springfem.Model(lat), lat.points)
    text = repr(r)
    assert "\n" not in text and len(text) < 250
    assert f"{r.n_zero} zero modes ({r.n_rigid} rigid, {r.n_floppy} floppy)" in text
    assert r.n_zero >= 3 * lat.n_nodes - lat.n_springs  # Maxwell: 48 - 33 at least
    assert f"modes {(3 * lat.n_nodes, r.n_floppy)}" in text
    assert "floppiness (16, 3)" in text and r.method in text


def test_constraints_repr_names_the_groups_and_the_held_coordinates():
    c = Constraints(fixed=[3, 1], lines={4: [0, 0, 2]}, planes={5: [0, 0, 1], 6: [1, 0, 0]},
                    prescribed={7: np.zeros(3)})
    # fixed and prescribed hold 3 coordinates a node, a line 2, a plane 1: 3*3 + 2 + 2 = 13
    assert repr(c) == ("Constraints(2 fixed [1, 3]; 1 on lines [4]; 2 on planes [5, 6]; "
                       "1 prescribed [7]: 13 coordinates held)")
    assert repr(Constraints()) == "Constraints(none)"
    many = repr(Constraints(fixed=range(1000)))
    assert len(many) < 100 and "1000 fixed [0, 1, 2, 3, 4, 5, 6, 7, ...]" in many
