"""Tests for springfem.analysis.geometry: closed forms, brute-force references, invariances."""

import numpy as np
import pytest

from springfem.analysis import geometry as g
from springfem.protocols import eta, goals

# --------------------------------------------------------------------------- builders


def tri_grid(n_rows, n_cols, a=1.0):
    """Triangular lattice patch: node i of row j at (i + (j mod 2) / 2, j sqrt(3) / 2) a.

    Returns positions (N, 3), counter-clockwise triangles (T, 3) and the row of each node.
    """
    j, i = np.divmod(np.arange(n_rows * n_cols), n_cols)
    x = np.stack([(i + (j % 2) / 2.0) * a, j * np.sqrt(3) / 2.0 * a, 0.0 * i], axis=1)
    tris = []
    for r in range(n_rows - 1):
        lo, hi = r * n_cols + np.arange(n_cols), (r + 1) * n_cols + np.arange(n_cols)
        if r % 2 == 0:
            tris += [np.stack([lo[:-1], lo[1:], hi[:-1]], 1),
                     np.stack([lo[1:], hi[1:], hi[:-1]], 1)]
        else:
            tris += [np.stack([lo[:-1], lo[1:], hi[1:]], 1),
                     np.stack([lo[:-1], hi[1:], hi[:-1]], 1)]
    return x, np.concatenate(tris), j


def hinges_from_triangles(tris):
    """Hinge rows (a, b, c, d): triangle 1 = (a, b, c) holds edge b->c, triangle 2 = (d, c, b)."""
    first = {}
    for p, q, r in tris:
        for a, b, c in ((p, q, r), (q, r, p), (r, p, q)):
            first[(b, c)] = a
    return np.array([(a, b, c, first[(c, b)]) for (b, c), a in first.items()
                     if (c, b) in first and b < c])


def icosahedron():
    t = (1 + np.sqrt(5)) / 2
    x = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]])
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]])
    return x / np.linalg.norm(x, axis=1, keepdims=True), f


def icosphere(levels, R=1.0):
    x, f = icosahedron()
    for _ in range(levels):
        # One new node per edge; edge k of face t runs from corner k to corner k+1.
        edges = np.sort(np.stack([f, np.roll(f, -1, axis=1)], axis=2), axis=2).reshape(-1, 2)
        uniq, inv = np.unique(edges, axis=0, return_inverse=True)
        ab, bc, ca = (len(x) + inv.reshape(-1, 3)).T
        a, b, c = f.T
        x = np.vstack([x, x[uniq].mean(axis=1)])
        x /= np.linalg.norm(x, axis=1, keepdims=True)
        f = np.concatenate([np.stack(q, 1) for q in
                            ((a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca))])
    return R * x, f


def random_rotation(rng, d):
    q, r = np.linalg.qr(rng.standard_normal((d, d)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return q


def signed_normals(x, tris):
    return np.cross(x[tris[:, 1]] - x[tris[:, 0]], x[tris[:, 2]] - x[tris[:, 0]])


# --------------------------------------------------------------------------- test helpers


def test_tri_grid_is_counter_clockwise_and_hinges_follow_convention():
    x, tris, _ = tri_grid(4, 5)
    assert np.all(signed_normals(x, tris)[:, 2] > 0)
    h = hinges_from_triangles(tris)
    n_edges = len({tuple(sorted(e)) for t in tris for e in zip(t, np.roll(t, -1))})
    n_boundary = 2 * (4 - 1) + 2 * (5 - 1)
    assert len(h) == n_edges - n_boundary
    tri_set = {tuple(np.roll(t, k)) for t in tris for k in range(3)}
    assert all((a, b, c) in tri_set and (d, c, b) in tri_set for a, b, c, d in h)


# --------------------------------------------------------------------------- angular deficit


def test_icosahedron_deficits_are_4pi_over_12_and_sum_to_4pi():
    x, f = icosahedron()
    deficit, boundary = g.angular_deficit(2.7 * x, f)
    assert not boundary.any()
    np.testing.assert_allclose(deficit, 4 * np.pi / 12, rtol=1e-12)
    assert deficit.sum() == pytest.approx(4 * np.pi, rel=1e-12)


def test_gauss_bonnet_on_a_bumpy_closed_surface():
    x, f = icosphere(2)
    rng = np.random.default_rng(0)
    x = x * (1 + 0.2 * rng.uniform(size=(len(x), 1)))
    assert g.angular_deficit(x, f)[0].sum() == pytest.approx(4 * np.pi, rel=1e-10)


def test_flat_sheet_interior_deficit_zero_boundary_nan():
    x, tris, _ = tri_grid(6, 7)
    rng = np.random.default_rng(1)
    x[:, :2] += 0.1 * rng.uniform(-1, 1, size=(len(x), 2))  # irregular but planar
    deficit, boundary = g.angular_deficit(x, tris)
    degree = np.bincount(np.unique(np.sort(np.concatenate(
        [tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1), axis=0).ravel())
    np.testing.assert_array_equal(boundary, degree < 6)
    assert np.all(np.isnan(deficit[boundary]))
    np.testing.assert_allclose(deficit[~boundary], 0.0, atol=1e-12)
    assert (~boundary).sum() == (6 - 2) * (7 - 2)


@pytest.mark.parametrize("h", [0.0, 0.3, 1.0, 2.5])
def test_hexagonal_pyramid_apex_deficit(h):
    phi = np.arange(6) * np.pi / 3
    x = np.vstack([[0, 0, h], np.stack([np.cos(phi), np.sin(phi), 0 * phi], 1)])
    tris = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    deficit, boundary = g.angular_deficit(x, tris)
    expected = 2 * np.pi - 6 * np.arccos((0.5 + h**2) / (1 + h**2))
    assert deficit[0] == pytest.approx(expected, abs=1e-12)
    assert boundary.tolist() == [False] + [True] * 6
    if h > 0:
        assert deficit[0] > 0


def test_saddle_has_negative_deficit():
    phi = np.arange(8) * np.pi / 4
    rim = np.stack([np.cos(phi), np.sin(phi), 0.5 * (-1.0) ** np.arange(8)], 1)
    x = np.vstack([[0, 0, 0], rim])
    tris = np.array([[0, 1 + k, 1 + (k + 1) % 8] for k in range(8)])
    assert g.angular_deficit(x, tris)[0][0] < -0.1


# --------------------------------------------------------------------------- dihedral angles


def folded_hinge(theta):
    """Hinge with edge b-c along x; d rotated by theta about the edge, a fixed in the plane."""
    return np.array([[0.5, -1, 0], [0, 0, 0], [1, 0, 0], [0.5, np.cos(theta), np.sin(theta)]])


@pytest.mark.parametrize("theta", [0.0, 0.1, -0.7, 1.5, 2.9, -3.0])
def test_dihedral_angles_of_folded_hinge(theta):
    x = folded_hinge(theta)
    rng = np.random.default_rng(2)
    Q, t = random_rotation(rng, 3), rng.standard_normal(3)
    got = g.dihedral_angles(x @ Q.T + t, np.array([[0, 1, 2, 3]]))
    assert got.shape == (1,)
    assert got[0] == pytest.approx(theta, abs=1e-12)


def test_dihedral_angles_flat_grid_zero_and_shape():
    x, tris, _ = tri_grid(4, 4)
    h = hinges_from_triangles(tris)
    theta = g.dihedral_angles(x, h)
    assert theta.shape == (len(h),)
    np.testing.assert_allclose(theta, 0.0, atol=1e-14)


# --------------------------------------------------------------------------- mean curvature


@pytest.mark.parametrize("R", [1.0, 3.0])
def test_mean_curvature_sphere(R):
    x, f = icosphere(3, R)
    assert np.all(np.einsum("ti,ti->t", signed_normals(x, f), x[f].mean(1)) > 0)  # outward
    H = g.mean_curvature(x, f)
    np.testing.assert_allclose(H, 1 / R, rtol=1e-3)
    np.testing.assert_allclose(g.mean_curvature(x, f[:, ::-1]), -1 / R, rtol=1e-3)


def test_mean_curvature_flat_sheet_zero_boundary_nan():
    x, tris, _ = tri_grid(6, 6)
    rng = np.random.default_rng(3)
    x[:, :2] += 0.1 * rng.uniform(-1, 1, size=(len(x), 2))
    Q = random_rotation(rng, 3)
    H = g.mean_curvature(x @ Q.T, tris)
    boundary = g.boundary_nodes(tris, len(x))
    assert np.all(np.isnan(H[boundary]))
    np.testing.assert_allclose(H[~boundary], 0.0, atol=1e-12)


def test_mean_curvature_cylinder_is_half_inverse_radius():
    x, tris, _ = tri_grid(12, 12, a=0.2)
    x3, R = goals.wrap_on_cylinder(x, np.pi)
    H = g.mean_curvature(x3, tris)
    interior = ~g.boundary_nodes(tris, len(x))
    # Triangles are counter-clockwise seen from +z: normals point at the axis, the sheet
    # bends towards them, hence the minus sign.
    np.testing.assert_allclose(H[interior], -1 / (2 * R), rtol=1e-6)


# --------------------------------------------------------------------------- kabsch


@pytest.mark.parametrize("d", [2, 3])
def test_kabsch_recovers_rigid_motion(d):
    rng = np.random.default_rng(10 + d)
    x = rng.standard_normal((20, d))
    Q, t = random_rotation(rng, d), rng.standard_normal(d) * 5
    y = x @ Q.T + t
    R, tt, rmsd = g.kabsch(x, y)
    np.testing.assert_allclose(R, Q, atol=1e-12)
    np.testing.assert_allclose(tt, t, atol=1e-12)
    assert rmsd < 1e-12
    np.testing.assert_allclose(g.align(x, y), y, atol=1e-12)


@pytest.mark.parametrize("d", [2, 3])
def test_kabsch_reflection_flag(d):
    rng = np.random.default_rng(20 + d)
    x = rng.standard_normal((15, d))
    M = random_rotation(rng, d) @ np.diag([1.0] * (d - 1) + [-1.0])  # improper
    y = x @ M.T + 1.0
    R, _, rmsd = g.kabsch(x, y)
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert rmsd > 0.1
    R, t, rmsd = g.kabsch(x, y, reflection=True)
    np.testing.assert_allclose(R, M, atol=1e-12)
    np.testing.assert_allclose(t, 1.0, atol=1e-12)
    assert rmsd < 1e-12
    # A proper motion is still found as such with reflection allowed.
    Q = random_rotation(rng, d)
    assert np.linalg.det(g.kabsch(x, x @ Q.T, reflection=True)[0]) == pytest.approx(1.0)


def test_kabsch_weights_ignore_outliers_and_rmsd_matches_definition():
    rng = np.random.default_rng(30)
    x = rng.standard_normal((12, 3))
    Q = random_rotation(rng, 3)
    y = x @ Q.T
    y[:3] += 10 * rng.standard_normal((3, 3))
    w = np.r_[np.zeros(3), np.ones(9)]
    R, t, rmsd = g.kabsch(x, y, weights=w)
    np.testing.assert_allclose(R, Q, atol=1e-12)
    assert rmsd < 1e-12
    R, t, rmsd = g.kabsch(x, y)
    assert rmsd == pytest.approx(np.sqrt(np.mean(np.sum((x @ R.T + t - y) ** 2, axis=1))))


# --------------------------------------------------------------------------- IPR


def test_ipr_single_and_even():
    assert g.ipr([0, 0, -0.3, 0, 0]) == pytest.approx(1.0)
    assert g.ipr(0.01 * (-1.0) ** np.arange(37)) == pytest.approx(37.0)
    assert g.ipr([1.0, 1.0, 0.0, 0.0]) == pytest.approx(2.0)
    with pytest.raises(ValueError):
        g.ipr(np.zeros(4))


def test_dihedral_change_ipr_one_hinge():
    x0, tris, _ = tri_grid(4, 4)
    h = hinges_from_triangles(tris)
    x1 = x0.copy()
    x1[0, 2] = 0.3  # corner node 0 is in one triangle only: one hinge folds
    value, psi = g.dihedral_change_ipr(x0, x1, h)
    assert value == pytest.approx(1.0)
    assert np.count_nonzero(np.abs(psi) > 1e-12) == 1
    assert np.abs(psi).max() == pytest.approx(np.arctan2(0.3, np.sqrt(3) / 2), rel=1e-12)
    rng = np.random.default_rng(4)
    with pytest.raises(ValueError):  # a rigid motion changes no dihedral angle
        g.dihedral_change_ipr(x0, x0 @ random_rotation(rng, 3).T + 1.0, h)


def test_dihedral_change_ipr_spread_and_wrapped():
    x0, tris, _ = tri_grid(5, 5)
    h = hinges_from_triangles(tris)
    x1 = x0.copy()
    x1[:, 2] = 0.05 * np.sin(x0[:, 0]) * np.cos(x0[:, 1])
    value, psi = g.dihedral_change_ipr(x0, x1, h)
    assert 1.0 < value <= len(h)
    assert np.all(np.abs(psi) <= np.pi)


# --------------------------------------------------------------------------- planes, areas


def test_fit_midplane_tilted_noisy_plane():
    rng = np.random.default_rng(5)
    normal = np.array([0.3, -0.4, 0.85])
    normal /= np.linalg.norm(normal)
    u = np.cross(normal, [1.0, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    st = rng.uniform(-5, 5, size=(400, 2))
    noise = 1e-3 * rng.standard_normal((400, 1)) * normal
    x = np.array([1.0, 2.0, -3.0]) + st @ np.stack([u, v]) + noise
    c, n, b = g.fit_midplane(x)
    np.testing.assert_allclose(n, normal, atol=1e-3)
    np.testing.assert_allclose(c, x.mean(0), atol=1e-12)
    assert abs((c - [1.0, 2.0, -3.0]) @ normal) < 1e-3
    np.testing.assert_allclose(b.T @ b, np.eye(2), atol=1e-12)
    np.testing.assert_allclose(b.T @ n, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(b[:, 0], b[:, 1]), n, atol=1e-12)
    assert g.fit_midplane(x * [1, 1, -1])[1][2] > 0  # orientation convention


@pytest.mark.parametrize("a", [1.0, 0.37, 2.5])
def test_area_per_node_of_equilateral_patch(a):
    x, tris, _ = tri_grid(5, 6, a)
    expected = len(tris) * np.sqrt(3) / 4 * a**2 / len(x)
    assert g.area_per_node(x, tris) == pytest.approx(expected, rel=1e-12)
    rng = np.random.default_rng(6)
    moved = x @ random_rotation(rng, 3).T + rng.standard_normal(3)
    assert g.area_per_node(moved, tris) == pytest.approx(expected, rel=1e-12)
    assert g.projected_area(x, tris, normal=[0, 0, -2.0]) == pytest.approx(expected * len(x))
    assert g.projected_area(x, tris, normal=[1.0, 0, 0]) == pytest.approx(0.0, abs=1e-12)


def test_projected_area_of_crumpled_sheet():
    x, tris, _ = tri_grid(6, 6)
    flat = g.projected_area(x, tris)
    x[:, 2] = 0.3 * np.sin(2 * x[:, 0])
    surface = 0.5 * np.linalg.norm(signed_normals(x, tris), axis=1).sum()
    assert flat < surface
    assert g.projected_area(x, tris) < surface
    assert g.projected_area(x, tris, normal=[0, 0, 1]) == pytest.approx(flat)


def test_projected_area_counts_a_fold_over_once():
    # Three strips, the middle one folded back over the first: a z-fold seen from above.
    x = np.array([[0, 0, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0], [1, 0, 0.1], [1, 1, 0.1],
                  [3, 0, 0.2], [3, 1, 0.2]], float)
    tris = np.array([[0, 2, 3], [0, 3, 1], [2, 4, 5], [2, 5, 3], [4, 6, 7], [4, 7, 5]])
    assert g.projected_area(x, tris, normal=[0, 0, 1]) == pytest.approx(3.0)


# --------------------------------------------------------------------------- cylinder wrap


@pytest.mark.parametrize("angle", [np.pi / 3, np.pi, 3 * np.pi / 2])
def test_wrap_on_cylinder_is_isometric_along_y_and_on_radius(angle):
    x, _, rows = tri_grid(7, 5, a=1.3)
    x3, R = goals.wrap_on_cylinder(x, angle)
    W = np.ptp(x[:, 1])
    assert R == pytest.approx(W / angle)
    np.testing.assert_allclose(x3[:, 0], x[:, 0])
    np.testing.assert_allclose(np.hypot(x3[:, 1], x3[:, 2]), R)
    phi = np.arctan2(x3[:, 1], -x3[:, 2])
    np.testing.assert_allclose(R * (phi - phi[0]), x[:, 1] - x[0, 1], atol=1e-12)
    np.testing.assert_allclose(phi.min(), -angle / 2)
    np.testing.assert_allclose(phi.max(), angle / 2)
    # Chords never exceed the flat distances (isometric embedding); same-row distances kept.
    d_flat = np.linalg.norm(x[:, None] - x[None], axis=2)
    d_3d = np.linalg.norm(x3[:, None] - x3[None], axis=2)
    assert np.all(d_3d <= d_flat + 1e-12)
    same = rows[:, None] == rows[None]
    np.testing.assert_allclose(d_3d[same], d_flat[same], atol=1e-12)
    # The rows land on the goal profile.
    np.testing.assert_allclose(eta.row_profile(x3, rows), goals.goal_profile(7, R, angle),
                               atol=1e-12)


def test_row_profile_orders_by_row_and_averages():
    rng = np.random.default_rng(7)
    rows = rng.permutation(np.repeat([5, 2, 9], 4))
    x = rng.standard_normal((12, 3))
    prof = eta.row_profile(x, rows)
    expected = [x[rows == r][:, 1:].mean(0) for r in (2, 5, 9)]
    np.testing.assert_allclose(prof, expected)


# --------------------------------------------------------------------------- arc distance


def brute_arc_distance(p, R, angle, n=40001):
    phi = np.linspace(-angle / 2, angle / 2, n)
    arc = R * np.stack([np.sin(phi), -np.cos(phi)], 1)
    return np.linalg.norm(p[:, None, :] - arc[None], axis=2).min(axis=1)


@pytest.mark.parametrize("angle", [0.5, np.pi, 3 * np.pi / 2, 2 * np.pi])
def test_arc_distance_matches_brute_force(angle):
    rng = np.random.default_rng(8)
    R = 1.7
    p = rng.uniform(-3, 3, size=(60, 2))
    np.testing.assert_allclose(eta.arc_distance(p, R, angle), brute_arc_distance(p, R, angle),
                               atol=1e-4)


def test_arc_distance_zero_on_arc_and_end_points():
    R, angle = 2.0, np.pi
    np.testing.assert_allclose(eta.arc_distance(goals.goal_profile(9, R, angle), R, angle), 0,
                               atol=1e-15)
    # Beyond the ends (on the full circle, outside the arc) the nearest point is an end.
    p = R * np.array([[np.sin(2.0), -np.cos(2.0)]])
    end = R * np.array([np.sin(np.pi / 2), -np.cos(np.pi / 2)])
    assert eta.arc_distance(p, R, angle)[0] == pytest.approx(np.linalg.norm(p[0] - end))


# --------------------------------------------------------------------------- align to arc, eta


def rigid2d(p, theta, t):
    c, s = np.cos(theta), np.sin(theta)
    return p @ np.array([[c, -s], [s, c]]).T + t


@pytest.mark.parametrize("theta", [0.4, np.pi - 0.2, -2.5])
def test_align_to_arc_recovers_a_moved_goal(theta):
    R, angle = 1.5, 3 * np.pi / 2
    moved = rigid2d(goals.goal_profile(10, R, angle), theta, [3.0, -1.0])
    aligned, Z = eta.align_to_arc(moved, R, angle)
    np.testing.assert_allclose(Z, 0.0, atol=1e-8)
    aligned_rev, Z_rev = eta.align_to_arc(moved[::-1], R, angle)  # reversed orientation
    np.testing.assert_allclose(Z_rev, 0.0, atol=1e-8)
    # Distances within the profile are preserved (rigid motion).
    np.testing.assert_allclose(np.linalg.norm(np.diff(aligned, axis=0), axis=1),
                               np.linalg.norm(np.diff(moved, axis=0), axis=1))


def test_align_to_arc_beats_a_grid_of_rigid_motions():
    rng = np.random.default_rng(9)
    R, angle = 1.0, np.pi
    profile = goals.goal_profile(8, R, angle) * [1.3, 0.6] + 0.05 * rng.standard_normal((8, 2))
    aligned, Z = eta.align_to_arc(profile, R, angle)
    assert np.all(np.isclose(np.linalg.det(np.cov((aligned - aligned.mean(0)).T)),
                             np.linalg.det(np.cov((profile - profile.mean(0)).T))))
    cost = np.sum(Z**2)
    c = profile.mean(0)
    th, ty, tz = np.meshgrid(np.linspace(-np.pi, np.pi, 73), np.linspace(-1, 1, 21),
                             np.linspace(-1.5, 0.5, 21), indexing="ij")
    th, t = th.ravel(), np.stack([ty.ravel(), tz.ravel()], 1)
    rot = np.stack([np.cos(th), -np.sin(th), np.sin(th), np.cos(th)], 1).reshape(-1, 2, 2)
    q = np.einsum("gij,nj->gni", rot, profile - c) + t[:, None, :]
    z = eta.arc_distance(q.reshape(-1, 2), R, angle).reshape(len(th), -1)
    assert cost <= np.min(np.sum(z**2, axis=1)) + 1e-12


def test_eta_zero_for_goal_shape_after_rigid_motion():
    x, _, rows = tri_grid(8, 8)
    angle = 3 * np.pi / 2
    shaped, R = goals.wrap_on_cylinder(x, angle)
    c, s = np.cos(0.8), np.sin(0.8)
    rot_x = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    shaped = shaped @ rot_x.T + [2.0, -1.0, 4.0]
    rng = np.random.default_rng(11)
    flat = x + [0, 0, 0] + 0.05 * rng.standard_normal(x.shape) * [0, 0, 1]
    out = eta.eta(shaped, flat, rows, R, angle)
    assert out["eta"] < 1e-12
    assert set(out) >= {"eta", "Z", "Z0", "profile", "profile0"}
    assert out["Z"].shape == out["Z0"].shape == (8,)
    assert out["profile"].shape == (8, 2)
    assert np.sum(out["Z0"] ** 2) > 0.1


def test_eta_exactly_one_when_shaped_equals_flat():
    x, _, rows = tri_grid(6, 6)
    rng = np.random.default_rng(12)
    flat = x.copy()
    flat[:, 2] = 0.1 * rng.standard_normal(len(x))
    out = eta.eta(flat.copy(), flat, rows, 1.2, np.pi)
    assert out["eta"] == 1.0


def test_eta_between_for_partially_shaped_sheet():
    x, _, rows = tri_grid(8, 8)
    angle = np.pi
    goal, R = goals.wrap_on_cylinder(x, angle)
    half, _ = goals.wrap_on_cylinder(x, angle / 3)  # sprang half-way back
    out = eta.eta(half, x, rows, R, angle)
    assert 0.05 < out["eta"] < 0.95
