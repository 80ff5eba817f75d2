"""Floppy modes: rigid motions, zero-mode counts, Maxwell-Calladine, floppiness, the scene."""


import numpy as np
import pytest
import scipy.linalg as la
from sheets import relaxed

import springfem
from springfem import lattices
from springfem.analysis.modes import (
    compatibility_matrix,
    floppiness_by_class,
    floppy_modes,
    rigid_modes,
    self_stress_count,
)

CORNERS_7 = [0, 6, 42, 48]  # nodes (0, 0), (6, 0), (0, 6), (6, 6) of a 7 x 7 sheet


def maxwell(lat, n_self_stress):
    """Maxwell-Calladine: floppy modes = 3N - S - 6 + states of self-stress."""
    return 3 * lat.n_nodes - lat.n_springs - 6 + n_self_stress


def null_space_floppiness(lat, x):
    """Reference floppiness at a stress-free state: null(C) (dense SVD) minus rigid motions."""
    N = la.null_space(compatibility_matrix(lat, x).toarray(), rcond=1e-6)
    R = rigid_modes(x)
    U, s, _ = np.linalg.svd(N - R @ (R.T @ N), full_matrices=False)
    Q = U[:, s > 0.5]
    return Q.shape[1], np.linalg.norm(Q.reshape(lat.n_nodes, 3, -1), axis=2)


# -- rigid motions ---------------------------------------------------------------------


def test_rigid_modes_are_orthonormal_rigid_motions():
    x = np.random.default_rng(0).standard_normal((30, 3)) * [3.0, 1.0, 0.2]
    R = rigid_modes(x)
    assert R.shape == (90, 6)
    np.testing.assert_allclose(R.T @ R, np.eye(6), atol=1e-13)
    # first order rigid: every pairwise distance changes by O(eps^2) only
    i, j = np.triu_indices(len(x), 1)
    d0 = np.linalg.norm(x[i] - x[j], axis=1)
    for col in R.T:
        y = x + 1e-6 * col.reshape(-1, 3)
        assert np.max(np.abs(np.linalg.norm(y[i] - y[j], axis=1) - d0)) < 1e-11
    # the span is that of the six textbook motions (translations, e_k x (x - centroid))
    c = x - x.mean(axis=0)
    B = np.concatenate([np.tile(np.eye(3), (len(x), 1)),
                        np.stack([np.cross(e, c).ravel() for e in np.eye(3)], axis=1)], axis=1)
    np.testing.assert_allclose(la.svdvals(R.T @ la.orth(B)), 1.0, atol=1e-12)


def test_rigid_modes_are_exact_zero_modes_of_free_sheets():
    flat = lattices.equilateral(6, 6)
    lat, x = relaxed("random", 6, 1e-2)
    # at an equilibrium (g = 0) translations and rotations are exact zero modes of H
    for model, y in ((springfem.Model(flat), flat.points), (springfem.Model(lat), x),
                     (springfem.Model(flat, bending="paper"), flat.points)):
        H = model.hessian(y)
        assert np.max(np.abs(H @ rigid_modes(y))) < 1e-12 * abs(H).max()


# -- counts ----------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("dense_max", [3000, 0], ids=["dense", "sparse"])
def test_free_flat_equilateral_sheet_zero_modes(dense_max):
    # Flat and unstressed, each bar's Hessian block is k u u^T with u in the plane: the
    # z rows and columns of H vanish, so all N out-of-plane displacements are zero modes.
    # In the plane the triangulated patch is rigid (2-D Maxwell count 2N - 3 = rank), which
    # leaves its 3 in-plane rigid motions (x, y translations, rotation about z).
    # n_zero = N + 3; 6 of them are rigid (the z translation and the two tilts are z modes),
    # so n_floppy = N - 3.
    lat = lattices.equilateral(8, 8)
    N = lat.n_nodes
    model = springfem.Model(lat)
    H = model.hessian(lat.points).toarray()
    assert np.max(np.abs(H[2::3])) < 1e-15 * np.max(np.abs(H))  # zero up to 1 - l / |x_ab|
    r = floppy_modes(model, lat.points, dense_max=dense_max)
    assert r.method == ("dense" if dense_max else "sparse")
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (N + 3, 6, N - 3) == (67, 6, 61)
    assert r.gap > 1e10 and r.threshold == pytest.approx(1e-8 * r.lambda_max)
    assert np.all(r.eigenvalues[:r.n_zero] <= r.threshold) and r.eigenvalues[r.n_zero] > 1e-3
    # floppy modes are the z displacements orthogonal to the 3 z-rigid motions
    np.testing.assert_allclose(r.modes.T @ r.modes, np.eye(N - 3), atol=1e-10)
    assert np.max(np.abs(r.floppiness[:, :2])) < 1e-6
    Rz = rigid_modes(lat.points)[2::3]
    np.testing.assert_allclose(r.floppiness[:, 2], np.sqrt(1 - np.sum(Rz**2, axis=1)),
                               atol=1e-8)
    # Maxwell-Calladine holds here too, with the S - (2N - 3) in-plane self-stresses
    n_ss = self_stress_count(lat, lat.points)
    assert n_ss == lat.n_springs - (2 * N - 3) == 36
    assert r.n_floppy == maxwell(lat, n_ss)


def test_relaxed_random_sheet_obeys_maxwell_and_edge_springs_remove_modes():
    lat, x = relaxed("random", 6, 1e-2)
    model = springfem.Model(lat)
    assert model.energy(x) < 1e-20 and np.ptp(x[:, 2]) > 0.1  # stress-free and non-planar
    r = floppy_modes(model, x)
    n_ss = self_stress_count(lat, x)
    # generic: no self-stress, 3N - S - 6 = 108 - 85 - 6 = 17 floppy modes
    assert n_ss == 0
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (23, 6, 17) == (maxwell(lat, 0) + 6, 6, 17)
    assert r.gap > 1e6
    # the same count from the compatibility matrix alone (dense null space)
    assert null_space_floppiness(lat, x)[0] == 17
    # edge springs at their lengths in x: still stress-free, more constraints
    edge = lattices.with_edge_springs(lat, reference=x)
    model_e = springfem.Model(edge)
    assert model_e.energy(x) < 1e-20
    r_e = floppy_modes(model_e, x)
    n_ss_e = self_stress_count(edge, x)
    assert r_e.n_floppy < r.n_floppy and r_e.n_rigid == 6
    assert r_e.n_floppy == maxwell(edge, n_ss_e)
    # the extra springs remove all 17 floppy (edge) modes; the others are redundant
    extra = edge.n_springs - lat.n_springs
    assert (r_e.n_floppy, n_ss_e) == (0, extra - r.n_floppy)
    assert not np.any(r_e.floppiness)


def test_self_stress_sparse_path_matches_dense():
    lat, x = relaxed("random", 6, 1e-2)
    edge = lattices.with_edge_springs(lat, reference=x)
    for sheet, y in ((lat, x), (edge, x), (lat, lat.points)):
        assert self_stress_count(sheet, y, dense_max=0) == self_stress_count(sheet, y)


# -- floppiness ------------------------------------------------------------------------


def test_floppiness_lies_in_unit_interval_and_is_largest_on_the_perimeter():
    lat, x = relaxed("random", 7, 1e-2)
    r = floppy_modes(springfem.Model(lat), x)
    F = r.floppiness
    assert F.shape == (lat.n_nodes, 3) and r.n_floppy == 21
    assert np.all((F >= 0) & (F <= 1))
    assert np.sum(F**2) == pytest.approx(r.n_floppy, rel=1e-10)  # trace of the projector
    n, F_ref = null_space_floppiness(lat, x)
    assert n == r.n_floppy
    np.testing.assert_allclose(F, F_ref, atol=1e-8)
    perimeter = lat.boundary_nodes()
    assert F[perimeter].mean() > 2 * F[~perimeter].mean()


@pytest.mark.slow
def test_vertical_corner_displacements_of_a_puckered_sheet_are_almost_floppy():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    assert r.n_floppy == maxwell(lat, self_stress_count(lat, x)) == 21
    n, F_ref = null_space_floppiness(lat, x)
    np.testing.assert_allclose(r.floppiness, F_ref, atol=1e-8)
    # Where on the zero-energy manifold the sheet lands depends on the relaxation's path;
    # what holds everywhere (start seeds 0-5): the two-spring corners (0 and 42) move almost
    # only floppily (F_z > 0.9), the three-spring ones less (0.67-0.93), and every corner more
    # than the interior nodes on average (about 0.4).
    Fz = r.floppiness[CORNERS_7, 2]
    assert np.all(Fz[[0, 2]] > 0.9), Fz
    assert np.all(Fz > r.floppiness[~lat.boundary_nodes(), 2].mean()), Fz
    # A corner with two springs moves normal to their plane as a one-node mechanism q; its
    # floppy part (q minus the rigid motions) gives the lower bound F_z >= |q_f . e_z| / |q_f|.
    R = rigid_modes(x)
    for c in (0, 42):
        ends = lat.springs[(lat.springs == c).any(axis=1)].ravel()
        p, q_ = ends[ends != c]  # exactly two springs
        normal = np.cross(x[p] - x[c], x[q_] - x[c])
        q = np.zeros(3 * lat.n_nodes)
        q[3 * c:3 * c + 3] = normal / np.linalg.norm(normal)
        qf = q - R @ (R.T @ q)
        assert r.floppiness[c, 2] >= abs(qf[3 * c + 2]) / np.linalg.norm(qf) - 1e-12


def rigid_projector_diagonal(x):
    """diag of the projector onto the 6 rigid motions, in closed form: (N, 3).

    Translations give 1/N per coordinate. Rotations about the centroid, u_j = w x c_j =
    A_j w with A_j = -[c_j]_x, are orthogonal to them and have the Gram matrix
    sum A_j^T A_j = I (the inertia tensor sum |c|^2 1 - c c^T), so their projector's
    block at node j is A_j I^-1 A_j^T.
    """
    c = x - x.mean(axis=0)
    inertia = np.sum(c * c) * np.eye(3) - c.T @ c
    cross = np.zeros((len(c), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -c[:, 2], c[:, 1], -c[:, 0]
    cross -= np.transpose(cross, (0, 2, 1))  # [c]_x
    blocks = cross @ np.linalg.inv(inertia) @ np.transpose(cross, (0, 2, 1))
    return 1.0 / len(c) + np.diagonal(blocks, axis1=1, axis2=2)


def test_null_space_reading_adds_the_rigid_motions():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    assert r.n_rigid == 6
    assert np.all(r.floppiness_null >= r.floppiness - 1e-12)
    # the zero-mode space is the floppy subspace plus the six rigid motions, orthogonally
    np.testing.assert_allclose(r.floppiness_null**2 - r.floppiness**2,
                               rigid_projector_diagonal(x), atol=1e-9)
    assert np.sum(r.floppiness_null**2) == pytest.approx(r.n_zero, rel=1e-10)
    assert r.reading("include") is r.floppiness_null and r.reading() is r.floppiness
    with pytest.raises(ValueError, match="rigid"):
        r.reading("keep")


def test_rigid_only_null_space_gives_the_rigid_projector():
    # edge springs at their lengths in x remove every floppy mode of the random sheet: the
    # null space is the six rigid motions, and the included reading is their projector
    lat, x = relaxed("random", 6, 1e-2)
    edge = lattices.with_edge_springs(lat, reference=x)
    r = floppy_modes(springfem.Model(edge), x)
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (6, 6, 0)
    assert not np.any(r.floppiness)
    np.testing.assert_allclose(r.floppiness_null, np.sqrt(rigid_projector_diagonal(x)),
                               atol=1e-9)


def test_floppiness_by_class_of_a_puckered_sheet():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    s = floppiness_by_class(r.floppiness, lat)
    counts = {k: v["nodes"] for k, v in s["classes"].items()}
    assert counts == {"acute_corner": 2, "obtuse_corner": 2, "boundary": 20, "interior": 25}
    assert [c["node"] for c in s["corners"]] == CORNERS_7
    assert [c["class"] for c in s["corners"]] == ["acute_corner", "obtuse_corner",
                                                   "acute_corner", "obtuse_corner"]
    assert [(c["col"], c["row"]) for c in s["corners"]] == [(0, 0), (6, 0), (0, 6), (6, 6)]
    np.testing.assert_allclose([c["F"] for c in s["corners"]], r.floppiness[CORNERS_7])
    interior = ~lat.boundary_nodes()
    np.testing.assert_allclose(s["classes"]["interior"]["F"],
                               r.floppiness[interior].mean(axis=0))
    side = lat.boundary_nodes()
    side[CORNERS_7] = False
    np.testing.assert_allclose(s["classes"]["boundary"]["F"], r.floppiness[side].mean(axis=0))
