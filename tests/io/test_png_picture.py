"""What a PNG shows: colour bars that say their unit, the springs, a translucent goal."""

import numpy as np
import pytest

from springfem import io, lattices
from springfem.io import png

pv = pytest.importorskip("pyvista")


@pytest.fixture
def meshes(monkeypatch):
    """Every ``add_mesh`` of a render: the mesh and the keyword arguments it was drawn with."""
    drawn = []
    real = pv.Plotter.add_mesh

    def add_mesh(self, mesh, **kwargs):
        drawn.append((mesh.copy(), kwargs))
        return real(self, mesh, **kwargs)

    monkeypatch.setattr(pv.Plotter, "add_mesh", add_mesh)
    return drawn


def _render(tmp_path, *args, **kwargs):
    path = io.snapshot_png(tmp_path / "x.png", *args, window_size=(160, 120), **kwargs)
    if path is None:
        pytest.skip("off-screen rendering unavailable here")
    return path


def test_the_height_colour_bar_says_its_unit_and_the_values_are_in_it(tmp_path, meshes):
    lat = lattices.equilateral(3, 3, a=2.0)
    x = lat.points + [0.0, 0.0, 1.0]  # z = 1 everywhere: half a lattice spacing
    _render(tmp_path, lat, x)
    (surface, kw), = meshes
    assert kw["scalar_bar_args"]["title"] == "height z / a" == png.LABELS["height"]
    np.testing.assert_allclose(surface.point_data["height z / a"], 0.5)


def test_the_goal_is_drawn_translucent_with_the_springs(tmp_path, meshes):
    lat = lattices.equilateral(3, 3)
    points = np.array([[0.0, 0.0, -1.0], [3.0, 0.0, -1.0], [0.0, 3.0, -1.0]])
    _render(tmp_path, lat, springs=True, goal=(points, np.array([[0, 1, 2]])))
    assert len(meshes) == 3  # the sheet, the goal, the springs
    goal = [(m, kw) for m, kw in meshes if kw.get("opacity") is not None]
    (mesh, kw), = goal
    assert kw["opacity"] == png.GOAL_OPACITY < 1
    np.testing.assert_array_equal(mesh.points, points)
    springs = [m for m, kw in meshes if m.n_lines]
    assert len(springs) == 1 and springs[0].n_lines == lat.n_springs


def test_a_goal_picture_differs_from_one_without(tmp_path):
    lat = lattices.equilateral(3, 3)
    points = np.array([[-1.0, -1.0, -0.5], [4.0, -1.0, -0.5], [-1.0, 4.0, -0.5]])
    plain = _render(tmp_path / "a", lat, view="z").read_bytes()
    with_goal = _render(tmp_path / "b", lat, view="z",
                        goal=(points, np.array([[0, 1, 2]]))).read_bytes()
    assert plain != with_goal


@pytest.mark.parametrize("goal, match", [
    ((np.zeros((3, 2)), np.array([[0, 1, 2]])), "shape \\(M, 3\\)"),
    ((np.zeros((3, 3)), np.array([[0, 1, 3]])), "indexing its 3 points"),
    ((np.zeros((3, 3)), np.array([[0.0, 1.0, 2.0]])), "integers"),
    (np.zeros((3, 3)), "a pair"),
])
def test_a_bad_goal_is_a_clear_error(tmp_path, goal, match):
    with pytest.raises(ValueError, match=match):
        io.snapshot_png(tmp_path / "x.png", lattices.equilateral(3, 3), goal=goal)
