"""The goal surface a shape PNG shows: on the goal, covering it, moved with the sheet."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from springfem import io
from springfem.protocols import goals, shape
from springfem.scene import run_scene


def _area(points, triangles):
    a, b, c = (points[triangles[:, k]] for k in range(3))
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()


def test_the_cylinder_mesh_is_the_goal_arc_over_the_sheet_length():
    R, angle = 1.3, 1.5 * np.pi
    x_start = np.array([[-2.0, 0.0, -R], [3.0, 0.0, -R]])
    p, t = goals.goal_mesh({"surface": "cylinder", "R": R, "angle": angle}, x_start, n=64)
    np.testing.assert_allclose(np.hypot(p[:, 1], p[:, 2]), R, rtol=1e-14)
    phi = np.arctan2(p[:, 1], -p[:, 2])
    assert np.abs(phi).max() == pytest.approx(angle / 2) and p[:, 0].min() == -2.0
    # a cylinder patch of length L and angle theta has area L R theta; chords lose
    # about 1 - sin(h) / h = h^2 / 6 of it, h half the angle step (here about 2e-4)
    assert _area(p, t) == pytest.approx(5.0 * R * angle, rel=1e-3)


def test_the_sphere_cap_and_saddle_meshes_lie_on_their_goals():
    R, th = 2.0, 0.8
    p, t = goals.goal_mesh({"surface": "sphere", "R": R, "theta_max": th}, None, n=80)
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), R, rtol=1e-14)
    assert np.arccos(-p[:, 2] / R).max() == pytest.approx(th)
    assert _area(p, t) == pytest.approx(2 * np.pi * R * R * (1 - np.cos(th)), rel=2e-3)
    c, hw = 0.3, (1.5, 0.7)
    p, t = goals.goal_mesh({"surface": "saddle", "curvature": c, "half_widths": hw}, None)
    np.testing.assert_allclose(p[:, 2], c * (p[:, 0] ** 2 - p[:, 1] ** 2), atol=1e-15)
    assert tuple(np.abs(p[:, :2]).max(axis=0)) == hw
    with pytest.raises(ValueError, match="unknown goal surface"):
        goals.goal_mesh({"surface": "torus"}, None)


def test_the_pictured_goal_moves_with_the_sheet():
    goal = {"surface": "cylinder", "R": 1.0, "angle": np.pi}
    rng = np.random.default_rng(3)
    phi = rng.uniform(-np.pi / 2, np.pi / 2, 20)
    x_start = np.column_stack([rng.uniform(0, 4, 20), np.sin(phi), -np.cos(phi)])
    rot = Rotation.from_euler("xyz", [0.3, -0.5, 1.1]).as_matrix()
    shift = np.array([2.0, -1.0, 0.5])
    r = {"goal": goal, "x_start": x_start, "x": x_start @ rot.T + shift, "eta": 0.0}
    pic = shape.picture(r)
    points, triangles = pic["goal"]
    p0, t0 = goals.goal_mesh(goal, x_start)
    np.testing.assert_allclose(points, p0 @ rot.T + shift, atol=1e-12)
    np.testing.assert_array_equal(triangles, t0)
    assert "eta = 0" in pic["title"] and "cylinder" in pic["title"]


def test_a_shape_scene_png_shows_its_goal_and_springs(tmp_path, monkeypatch):
    seen = {}

    def snapshot(path, lattice, x, **kwargs):
        seen.update(kwargs, x=x, n_nodes=lattice.n_nodes)
        return path

    monkeypatch.setattr(io, "snapshot_png", snapshot)
    result = run_scene({"lattice": {"type": "puckered", "rows": 5, "cols": 5},
                        "protocol": {"type": "shape"}, "output": {"png": "s.png"}},
                       out_dir=tmp_path)
    points, triangles = seen["goal"]
    assert seen["springs"] and seen["view"] == "x-oblique" and seen["n_nodes"] == 25
    assert f"eta = {result['eta']:.3g}" in seen["title"]
    # the goal, a cylinder of radius R about a line, sits among the sheet's nodes
    assert len(triangles) > 100 and np.ptp(points, axis=0).max() > result["R"]
    centre = points.mean(axis=0)
    assert np.linalg.norm(centre - seen["x"].mean(axis=0)) < 2 * result["R"]
