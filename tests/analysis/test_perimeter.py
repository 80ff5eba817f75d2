"""Node classes: corners of builder patches against their indices, acute / obtuse by degree."""

from pathlib import Path

import numpy as np
import pytest

from springfem import lattices
from springfem.analysis.perimeter import NODE_CLASSES, corner_nodes, node_classes

ROOT = Path(__file__).resolve().parents[2]


def index_corners(rows, cols):
    """Nodes (0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1), by index."""
    return sorted({0, cols - 1, (rows - 1) * cols, rows * cols - 1})


@pytest.mark.parametrize("rows", range(4, 14))
def test_corners_of_builder_patches_are_the_four_index_corners(rows):
    for cols in range(4, 14):
        for lat in (lattices.equilateral(rows, cols), lattices.puckered(rows, cols)):
            assert corner_nodes(lat).tolist() == index_corners(rows, cols), (rows, cols)


def test_classes_against_neighbour_counts():
    # independent of angles: on a builder patch a corner with 2 neighbours is acute, one
    # with 3 obtuse; every other node with fewer than 6 is boundary, the rest interior. The
    # 5 side nodes with 3 neighbours of a 7 x 7 sheet are boundary, not corners.
    for rows, cols in ((7, 7), (8, 8), (5, 9), (10, 6)):
        lat = lattices.random(rows, cols, seed=3)
        deg = lat.neighbour_count()
        expect = np.where(deg == 6, 3, 2)
        corners = index_corners(rows, cols)
        expect[corners] = np.where(deg[corners] == 2, 0, 1)
        cls = node_classes(lat)
        np.testing.assert_array_equal(cls, expect)
        assert np.bincount(cls, minlength=4)[:2].tolist() == [2, 2]
    lat = lattices.equilateral(7, 7)
    side3 = np.flatnonzero((lat.neighbour_count() == 3) & (node_classes(lat) == 2))
    assert set(side3) == {14, 28, 13, 27, 41}  # (0, 2), (0, 4), (6, 1), (6, 3), (6, 5)


def test_classes_are_geometric_invariants():
    # a rotated, scaled and shifted copy of the reference has the same classes
    lat = lattices.equilateral(8, 6)
    c, s = np.cos(0.7), np.sin(0.7)
    x = 2.5 * lat.points @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T + [3.0, -1.0, 4.0]
    np.testing.assert_array_equal(node_classes(lat, x), node_classes(lat))


def test_a_disk_has_no_corners():
    lat = lattices.from_mesh(ROOT / "meshes" / "disk.msh")
    assert len(corner_nodes(lat)) == 0
    cls = node_classes(lat)
    np.testing.assert_array_equal(cls == 2, lat.boundary_nodes())
    assert NODE_CLASSES[3] == "interior" and np.all(cls[~lat.boundary_nodes()] == 3)
