"""The k lowest modes of a state: rigid projection against the analytic rigid motions, counts
and gap, constrained modes, masses against dense generalized eigh, bad input."""

from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as la

import springfem
from springfem import lattices
from springfem.analysis.eigenmodes import eigenmodes, node_masses
from springfem.solvers.starts import flat_start


@lru_cache
def relaxed(bending, rows=7):
    """A random sheet relaxed from flat + 1e-2 noise: (model, x)."""
    lat = lattices.random(rows, rows, seed=1)
    model = springfem.Model(lat, bending=bending)
    res = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-12)
    assert res.converged
    return model, res.x


def analytic_rigid(x, about=None):
    """Translations and rotations ``e_c x (x - about)`` (3N, 6), not orthonormalised."""
    c = x - (x.mean(axis=0) if about is None else about)
    cols = [np.tile(np.eye(3)[a], len(x)) for a in range(3)]
    cols += [np.cross(np.eye(3)[a], c).ravel() for a in range(3)]
    return np.stack(cols, axis=1)


def flat(r):
    """Mode shapes (k, N, 3) as columns (3N, k)."""
    return r.modes.reshape(r.k, -1).T


def test_rigid_include_puts_the_analytic_rigid_motions_first_and_remove_takes_them_out():
    model, x = relaxed("paper")
    R = analytic_rigid(x)
    kept = eigenmodes(model, x, k=10, rigid="include")
    assert kept.n_rigid == 6 and kept.rigid == "include"
    assert np.max(la.subspace_angles(flat(kept)[:, :6], R)) < 1e-6
    removed = eigenmodes(model, x, k=4, rigid="remove")
    assert removed.n_rigid == 6 and removed.method == "shift-invert"
    assert np.max(np.abs(R.T @ flat(removed))) < 1e-8 * np.linalg.norm(R, axis=0).max()
    # the rigid motions are exact zero modes here: what is left is the rest of the spectrum
    np.testing.assert_allclose(removed.eigenvalues, kept.eigenvalues[6:], rtol=1e-8)
    assert removed.modes.shape == (4, 49, 3)
    np.testing.assert_allclose(flat(removed).T @ flat(removed), np.eye(4), atol=1e-10)
    assert np.all(removed.residuals < 1e-10)


def test_free_springs_sheet_counts_rigid_and_floppy_modes_and_the_gap():
    # 6 x 6 random sheet, springs only: 23 zero modes, 6 of them rigid (3N - S - 6 = 17)
    model, x = relaxed(None, rows=6)
    w = np.linalg.eigvalsh(model.hessian(x).toarray())
    threshold = 1e-8 * w[-1]
    assert np.sum(np.abs(w) <= threshold) == 23
    r = eigenmodes(model, x, k=20)
    assert (r.n_rigid, r.n_floppy, r.n_negative) == (6, 17, 0)
    np.testing.assert_allclose(r.threshold, threshold, rtol=1e-8)
    np.testing.assert_allclose(r.gap, w[23], rtol=1e-8)
    np.testing.assert_allclose(r.eigenvalues[17:], w[23:26], rtol=1e-8)
    few = eigenmodes(model, x, k=5)
    assert few.n_floppy == 5 and few.gap is None  # all within the threshold: a lower bound
    kept = eigenmodes(model, x, k=25, rigid="include")
    assert (kept.n_rigid, kept.n_floppy) == (6, 17) and kept.gap == pytest.approx(w[23])


@pytest.mark.parametrize("fixed, n_rigid", [([0], 3), ([0, 48], 1), ([0, 6, 42], 0)])
def test_constrained_modes_are_zero_at_fixed_nodes_and_match_dense_eigh(fixed, n_rigid):
    model, x = relaxed("paper")
    r = eigenmodes(model, x, k=6, constraints=springfem.Constraints(fixed=fixed))
    assert r.n_rigid == n_rigid and r.n_unknowns == 3 * (49 - len(fixed))
    assert np.all(r.modes[:, fixed] == 0.0)
    # reference: delete the fixed coordinates, project out the rigid motions that keep the
    # fixed nodes in place (rotations about the axis through them), dense eigh
    free = np.setdiff1d(np.arange(3 * 49), (3 * np.array(fixed)[:, None] + np.arange(3)))
    H = model.hessian(x).toarray()[np.ix_(free, free)]
    R = analytic_rigid(x)
    held = np.setdiff1d(np.arange(3 * 49), free)
    allowed = R @ la.null_space(R[held], rcond=1e-10)
    assert allowed.shape[1] == n_rigid
    Q = la.null_space(allowed[free].T) if n_rigid else np.eye(len(free))
    w, Y = np.linalg.eigh(Q.T @ H @ Q)
    np.testing.assert_allclose(r.eigenvalues, w[:6], rtol=1e-8)
    V = np.zeros((3 * 49, 6))
    V[free] = Q @ Y[:, :6]
    assert np.max(la.subspace_angles(flat(r), V)) < 1e-6


def test_line_and_plane_constraints_forbid_their_directions_in_every_mode():
    model, x = relaxed("paper")
    normal = np.array([0.0, 0.0, 1.0])
    cons = springfem.Constraints(fixed=[0], lines={6: [1.0, 0.0, 0.0]}, planes={42: normal})
    r = eigenmodes(model, x, k=5, constraints=cons)
    assert r.n_rigid == 0  # a rotation about node 0 moves node 6 off its line or 42 off plane
    np.testing.assert_allclose(r.modes[:, 6, 1:], 0.0, atol=1e-14)
    np.testing.assert_allclose(r.modes[:, 42] @ normal, 0.0, atol=1e-14)
    assert np.all(r.residuals < 1e-10) and np.all(r.eigenvalues > 0)


@pytest.mark.parametrize("kind", ["uniform", "area"])
def test_frequencies_are_the_square_roots_of_the_generalized_eigenvalues(kind):
    model, x = relaxed("paper")
    m = node_masses(model.lattice, kind, density=2.5)
    M = np.diag(np.repeat(m, 3))
    lam = la.eigh(model.hessian(x).toarray(), M, eigvals_only=True)
    r = eigenmodes(model, x, k=8, masses=kind, density=2.5)
    assert r.n_rigid == 6 and r.summary()["frequency_unit"] == "sqrt(k / m)"
    np.testing.assert_allclose(r.eigenvalues, lam[6:14], rtol=1e-8)
    np.testing.assert_allclose(r.frequencies, np.sqrt(lam[6:14]), rtol=1e-8)
    V = flat(r)
    np.testing.assert_allclose(V.T @ M @ V, np.eye(8), atol=1e-10)  # M-orthonormal
    np.testing.assert_allclose(eigenmodes(model, x, k=8, masses=m).eigenvalues, r.eigenvalues,
                               rtol=1e-12)


def test_area_masses_sum_to_the_sheet_area_and_uniform_masses_are_the_density():
    lat = lattices.equilateral(5, 5, a=2.0)
    area = len(lat.triangles) * np.sqrt(3) / 4 * 2.0**2
    np.testing.assert_allclose(node_masses(lat, "area", density=3.0).sum(), 3.0 * area)
    np.testing.assert_array_equal(node_masses(lat, "uniform", density=0.5), 0.5)
    assert eigenmodes(springfem.Model(lat), lat.points, k=3).frequencies is None


def test_lobpcg_gives_the_same_modes():
    model, x = relaxed("paper")
    a = eigenmodes(model, x, k=6)
    b = eigenmodes(model, x, k=6, method="lobpcg", tol=1e-10)
    assert b.method == "lobpcg"
    np.testing.assert_allclose(b.eigenvalues, a.eigenvalues, rtol=1e-8)
    assert np.max(la.subspace_angles(flat(a), flat(b))) < 1e-6


@pytest.mark.parametrize("kwargs, message", [
    ({"k": 0}, "k must be an integer >= 1"),
    ({"k": 2.5}, "k must be an integer >= 1"),
    ({"rigid": "keep"}, "rigid must be one of"),
    ({"masses": "lumped"}, "masses must be one of"),
    ({"masses": "area", "density": -1.0}, "density must be a number > 0"),
    ({"masses": np.ones(3)}, "masses must be None"),
    ({"method": "arnoldi"}, "method must be one of"),
    ({"rel_tol": 2.0}, "rel_tol must lie in"),
    ({"k": 500}, "k must lie in"),
])
def test_bad_input_is_a_clear_error(kwargs, message):
    lat = lattices.equilateral(4, 4)
    with pytest.raises(ValueError, match=message):
        eigenmodes(springfem.Model(lat), lat.points, **{"k": 3, **kwargs})



def test_a_loosely_relaxed_sheet_still_has_its_six_rigid_motions_projected_out():
    # gtol 1e-3: the rotations are no longer zero modes of H (their energy exceeds the
    # threshold), yet they are rigid motions of a load-free model and are projected out
    lat = lattices.random(7, 7, seed=1)
    model = springfem.Model(lat, bending="paper")
    x = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-3).x
    r = eigenmodes(model, x, k=6)
    assert r.n_rigid == 6 and r.rigid_energy > 100 * 1e-8
    R = analytic_rigid(x)
    assert np.max(np.abs(R.T @ flat(r))) < 1e-8 * np.linalg.norm(R, axis=0).max()
    Q = la.null_space(R.T)
    w = np.linalg.eigvalsh(Q.T @ model.hessian(x).toarray() @ Q)
    np.testing.assert_allclose(r.eigenvalues, w[:6], rtol=1e-8)


def test_a_load_leaves_only_the_rigid_motions_it_does_not_resist():
    # a harmonic pull onto the x axis through the centroid: at equilibrium only the
    # translation along x and the rotation about that axis cost nothing
    lat = lattices.random(7, 7, seed=1)
    c = lat.points.mean(axis=0)
    pull = springfem.potentials.radial(np.arange(lat.n_nodes), 1e-3, point=c)
    model = springfem.Model(lat, bending="paper", terms=[pull])
    res = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-10)
    assert res.converged
    kept = eigenmodes(model, res.x, k=4, rigid="include")
    assert kept.n_rigid == 2
    free = np.stack([np.tile([1.0, 0.0, 0.0], lat.n_nodes),
                     np.cross([1.0, 0.0, 0.0], res.x - c).ravel()], axis=1)
    assert np.max(la.subspace_angles(flat(kept)[:, :2], free)) < 1e-6
    removed = eigenmodes(model, res.x, k=2)
    assert removed.n_rigid == 2
    np.testing.assert_allclose(removed.eigenvalues, kept.eigenvalues[2:], rtol=1e-8)


def test_modes_result_repr_is_one_line_with_its_counts():
    lat = lattices.equilateral(4, 4)
    r = eigenmodes(springfem.Model(lat), lat.points, k=15)
    text = repr(r)
    assert "\n" not in text and len(text) < 200
    assert "15 modes from" in text and "6 rigid (remove), 13 floppy" in text
    assert "modes (15, 16, 3)" in text and r.method in text
