"""Shaping onto a sphere cap and a saddle: placements, nearest points, eta and its limits."""

import functools

import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.protocols import eta as eta_mod
from springfem.protocols import goals
from springfem.protocols.shape import GoalError, goal_eta, goal_start, shape


def random_rotation(rng):
    q = rng.standard_normal(4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


# -- placements ------------------------------------------------------------------------


def test_sphere_placement_keeps_great_circle_distance_from_the_middle():
    lat = lattices.equilateral(7, 7)
    R = 3.0
    x, theta_max = goals.wrap_on_sphere(lat.points, R)
    d = lat.points[:, :2] - 0.5 * (lat.points[:, :2].max(0) + lat.points[:, :2].min(0))
    r = np.linalg.norm(d, axis=1)
    np.testing.assert_allclose(np.linalg.norm(x, axis=1), R, rtol=1e-14)
    great_circle = R * np.arccos(np.clip(-x[:, 2] / R, -1, 1))
    np.testing.assert_allclose(great_circle, r, atol=1e-12)
    assert theta_max == pytest.approx(r.max() / R)
    # the azimuth of each node is kept, and the reach is the hemisphere limit
    np.testing.assert_allclose(np.arctan2(x[:, 1], x[:, 0])[r > 0],
                               np.arctan2(d[:, 1], d[:, 0])[r > 0], atol=1e-12)
    with pytest.raises(ValueError, match="hemisphere"):
        goals.wrap_on_sphere(lat.points, 0.99 * 2 * r.max() / np.pi)


def test_saddle_placement_is_a_geodesic_polar_map():
    c = 0.15
    # a dense ray: consecutive chords add up to the geodesic distance along the ray
    t = np.linspace(0.0, 4.0, 801)
    for direction in ([1.0, 0.0], [0.6, 0.8], [0.0, 1.0]):
        pts = np.vstack([t[:, None] * direction, -t[-1] * np.asarray(direction)[None]])
        x, _ = goals.wrap_on_saddle(pts, c)
        ray = x[:-1]
        assert np.allclose(ray[:, 2], c * (ray[:, 0] ** 2 - ray[:, 1] ** 2), atol=1e-13)
        chords = np.linalg.norm(np.diff(ray, axis=0), axis=1)
        assert np.sum(chords) == pytest.approx(4.0, rel=1e-5)
        # a geodesic leaves the saddle point in the prescribed direction
        assert np.allclose(ray[1, :2] / np.linalg.norm(ray[1, :2]), direction, atol=1e-4)
    # x axis: the parabola z = c x^2, landing where its arc length is the distance
    x, _ = goals.wrap_on_saddle(np.array([[-4.0, 0.0], [4.0, 0.0]]), c)
    u = x[1, 0]
    arc = (2 * c * u * np.hypot(1, 2 * c * u) + np.arcsinh(2 * c * u)) / (4 * c)
    assert abs(x[1, 1]) < 1e-14 and arc == pytest.approx(4.0, rel=1e-10)


def test_feet_are_the_nearest_points():
    rng = np.random.default_rng(3)
    p = rng.uniform(-4, 4, (25, 3))
    R, tm = 3.0, 1.1
    th, ph = np.meshgrid(np.linspace(0, tm, 300), np.linspace(-np.pi, np.pi, 600))
    cap = R * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), -np.cos(th)],
                       axis=-1).reshape(-1, 3)
    brute = np.sqrt(((p[:, None] - cap[None]) ** 2).sum(-1).min(1))
    exact = np.linalg.norm(p - goals.sphere_cap_foot(p, R, tm), axis=1)
    assert np.all(exact <= brute + 1e-12) and np.allclose(exact, brute, atol=1e-2)
    c, hw = 0.2, (3.0, 2.5)
    u, v = np.meshgrid(np.linspace(-hw[0], hw[0], 400), np.linspace(-hw[1], hw[1], 350))
    patch = np.column_stack([u.ravel(), v.ravel(), c * (u.ravel() ** 2 - v.ravel() ** 2)])
    brute = np.sqrt(((p[:, None] - patch[None]) ** 2).sum(-1).min(1))
    exact = np.linalg.norm(p - goals.saddle_foot(p, c, hw), axis=1)
    assert np.all(exact <= brute + 1e-12) and np.allclose(exact, brute, atol=1e-2)


def test_quadric_curvatures_of_goals():
    lat = lattices.equilateral(7, 7)
    x, _ = goals.wrap_on_saddle(lat.points, 0.05)
    k, res = eta_mod.quadric_curvatures(x)
    np.testing.assert_allclose(k, [-0.1, 0.1], atol=2e-3)
    x, _ = goals.wrap_on_sphere(lat.points, 20.0)
    k, _ = eta_mod.quadric_curvatures(x)
    np.testing.assert_allclose(k, [0.05, 0.05], rtol=2e-2)  # biased up by the r^4 term


# -- eta: the two limits -------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize(("surface", "curvature"), [("sphere", 0.25), ("saddle", 0.1)])
def test_eta_is_zero_for_a_sheet_that_keeps_the_goal_and_one_for_the_flat(surface, curvature):
    lat = lattices.equilateral(7, 7)
    x_flat = lat.points.copy()
    x_goal, goal = goal_start(lat, x_flat, surface, curvature=curvature)
    rows = lat.point_data["row"]
    # an all-springs sheet whose rest lengths are those of the placed nodes keeps the goal
    kept = springfem.lattices.Lattice(lat.points, lat.triangles, lat.springs,
                                      lattices.spring_lengths(lat.springs, x_goal), 1.0,
                                      point_data=lat.point_data)
    start = x_goal + 1e-4 * np.random.default_rng(0).standard_normal(x_goal.shape)
    res = springfem.relax(springfem.Model(kept), start, method="flow")
    assert res.converged and res.energy < 1e-15
    m = goal_eta(res.x, x_flat, rows, goal, x_goal)
    assert m["eta"] < 1e-6 and np.mean(m["Z0"] ** 2) > 0.01
    # ... also after any rigid motion: the alignment finds it again
    rng = np.random.default_rng(1)
    moved = x_goal @ random_rotation(rng).T + rng.uniform(-3, 3, 3)
    assert goal_eta(moved, x_flat, rows, goal, x_goal)["eta"] < 1e-12
    # the flat sheet itself: exactly 1, whatever rigid motion it had
    assert goal_eta(x_flat, x_flat, rows, goal, x_goal)["eta"] == 1.0
    flat_moved = x_flat @ random_rotation(rng).T + 1.0
    assert goal_eta(flat_moved, x_flat, rows, goal, x_goal)["eta"] == pytest.approx(1, abs=1e-9)
    # halfway between flat and goal (node by node) is in between
    half = goal_eta(0.5 * (x_goal + x_flat - x_flat.mean(0) + x_goal.mean(0)), x_flat, rows,
                    goal, x_goal)["eta"]
    assert 0.05 < half < 0.6


def test_alignment_is_not_fooled_by_a_flat_saddle_far_out():
    # On the bounded patch the best plane is the one through the saddle point: sliding the
    # flat sheet towards the flatter outskirts must not help (it would, on an unbounded saddle)
    lat = lattices.equilateral(7, 7)
    x_goal, goal = goal_start(lat, lat.points, "saddle", curvature=0.2)
    foot = functools.partial(goals.saddle_foot, c=0.2, half_widths=goal["half_widths"])
    aligned, Z0 = eta_mod.align_to_surface(lat.points, foot, x_goal)
    def cost(p):
        return np.sum(np.linalg.norm(p - foot(p), axis=1) ** 2)

    assert np.sum(Z0**2) == pytest.approx(cost(aligned), rel=1e-12)
    assert np.sum(Z0**2) < cost(aligned + [2.0, 2.0, 0.0])
    assert np.sum(Z0**2) < cost(aligned + [-2.0, 2.0, 0.0])
    # and it beats every level plane through the middle of the patch
    centred = lat.points - lat.points.mean(0)
    assert all(np.sum(Z0**2) < cost(centred + [0, 0, dz]) for dz in np.linspace(-1, 1, 41))


# -- the protocol ----------------------------------------------------------------------------


@pytest.mark.slow
def test_cylinder_path_gives_the_eta_of_the_existing_function():
    lat, angle = lattices.puckered(7, 7), 1.5 * np.pi
    new = shape(lat, surface="cylinder", angle=angle, bending="paper", edge_springs=0.1)
    old = shape(lat, bending="paper", edge_springs=0.1)  # the old signature and default angle
    rows = new["lattice"].point_data["row"]
    direct = eta_mod.eta(new["x"], new["x_flat"], rows, new["R"], angle)["eta"]
    assert new["eta"] == old["eta"] == direct
    assert new["curvature"] == pytest.approx(1 / new["R"]) and new["angle"] == angle
    assert new["surface"] == "cylinder" and 0 < new["eta"] < 1


@pytest.mark.slow
@pytest.mark.parametrize(("surface", "curvature", "goal_k"),
                         [("sphere", 0.15, [0.15, 0.15]), ("saddle", 0.1, [-0.2, 0.2])])
def test_all_equal_sheet_springs_back_flat(surface, curvature, goal_k):
    r = shape(lattices.puckered_equal(6, 6), surface=surface, curvature=curvature,
              bending="paper", edge_springs=0.1)
    assert r["converged"] and r["eta"] == pytest.approx(1.0, abs=1e-3)
    assert np.all(np.abs(r["fit_curvatures"]["shaped"]) < 1e-3)
    np.testing.assert_allclose(r["fit_curvatures"]["goal"], goal_k, rtol=0.1)
    assert r["surface"] == surface and r["curvature"] == curvature and r["angle"] is None


@pytest.mark.parametrize(("kw", "parameter"), [
    ({"surface": "sphere"}, "curvature"),
    ({"surface": "saddle", "curvature": -0.1}, "curvature"),
    ({"surface": "sphere", "curvature": 0.1, "angle": np.pi}, "angle"),
    ({"surface": "cylinder", "curvature": 0.1}, "curvature"),
    ({"surface": "cylinder", "angle": 7.0}, "angle"),
    ({"surface": "torus", "curvature": 0.1}, "surface"),
    ({"surface": "sphere", "curvature": 1.0}, "curvature"),  # beyond a hemisphere
])
def test_bad_goals_are_rejected_naming_the_parameter(kw, parameter):
    with pytest.raises(GoalError) as info:
        shape(lattices.equilateral(4, 4), bending=None, **kw)
    assert info.value.parameter == parameter and str(info.value).startswith(parameter)
    assert isinstance(info.value, ValueError)
