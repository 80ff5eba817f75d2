"""The ends of the spectrum: dense and shift-invert paths agree, negative and repeated
eigenvalues, the largest eigenvalue."""

from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
from sheets import relaxed

import springfem
from springfem import lattices
from springfem.analysis.modes import (
    floppy_modes,
    lowest_modes,
)
from springfem.solvers import linalg
from springfem.solvers.spectrum import largest_eigenvalue
from springfem.solvers.starts import flat_start

BACKENDS = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])


# -- eigen-solvers ---------------------------------------------------------------------


@lru_cache
def plate_20():
    """A flat 20 x 20 plate with paper hinges: its Hessian and its dense lowest 10 pairs."""
    lat = lattices.equilateral(20, 20)
    H = springfem.Model(lat, bending="paper").hessian(lat.points)
    return H, lowest_modes(H, k=10)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
def test_dense_and_sparse_shift_invert_agree_on_a_20_by_20_sheet(backend):
    # 6 rigid zero modes, then distinct bending modes (~1e-7 k: C = k a^2 / 3000)
    H, (w_d, V_d) = plate_20()
    w_s, V_s = lowest_modes(H, k=10, dense_max=0, backend=backend)
    assert w_d[6] > 1e-8 and np.all(np.diff(w_d[6:]) > 1e-3 * w_d[6])
    np.testing.assert_allclose(w_s, w_d, rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(la.svdvals(V_d[:, :6].T @ V_s[:, :6]), 1.0, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.sum(V_d[:, 6:] * V_s[:, 6:], axis=0)), 1.0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_sparse_path_shifts_past_negative_eigenvalues(backend):
    # H - 0.05 I: indefinite, so the first shifts fail to factorise and s grows to ~0.1;
    # the 23 zero modes of H become a cluster at -0.05 that is hardly separated from the
    # rest in (H + s I)^-1, where plain Lanczos has missed copies of it (the deflation
    # step of lowest_modes must find them)
    lat, x = relaxed("random", 6, 1e-2)
    H = springfem.Model(lat).hessian(x) - 0.05 * sp.identity(3 * lat.n_nodes, format="csr")
    w_d, _ = lowest_modes(H, k=30)
    assert w_d[0] < 0
    w_s, V_s = lowest_modes(H, k=30, dense_max=0, backend=backend)
    np.testing.assert_allclose(w_s, w_d, atol=1e-12)
    np.testing.assert_allclose(V_s.T @ V_s, np.eye(30), atol=1e-10)
    # all below -0.049: the 23 zero modes of H (its first non-zero eigenvalue is ~3e-3)
    w_t, _ = lowest_modes(H, tol=-0.049, n_above=2, dense_max=0, backend=backend)
    np.testing.assert_allclose(w_t, w_d[:len(w_t)], atol=1e-12)
    assert np.sum(w_t <= -0.049) == len(w_t) - 2 == 23


@pytest.mark.parametrize("backend", BACKENDS)
def test_sparse_path_finds_every_copy_of_a_repeated_eigenvalue(backend):
    # 30 identical blocks: each eigenvalue 30-fold, exactly. Indefinite, so the shift grows
    # to ~0.1 and the -0.05 cluster is barely separated from -0.048 in (H + s I)^-1: plain
    # Lanczos then returns only 13-22 of its 30 copies; the deflated searches must add them.
    rng = np.random.default_rng(0)
    U = la.qr(rng.standard_normal((5, 5)))[0]
    block = sp.csr_matrix(U @ np.diag([-0.05, -0.048, -0.04, 1.0, 2.0]) @ U.T)
    H = sp.kron(sp.identity(30), block).tocsr()
    w, V = lowest_modes(H, tol=-0.049, n_above=1, dense_max=0, backend=backend)
    np.testing.assert_allclose(w, [-0.05] * 30 + [-0.048], atol=1e-8)
    np.testing.assert_allclose(V.T @ V, np.eye(31), atol=1e-10)
    assert np.max(np.abs(H @ V - V * w)) < 1e-6
    w, V = lowest_modes(H, k=40, dense_max=0, backend=backend)
    np.testing.assert_allclose(w, [-0.05] * 30 + [-0.048] * 10, atol=1e-8)


def test_a_frustrated_flat_start_is_a_saddle():
    # rest lengths 1 +- 5 %: the flat sheet is stressed, and compressed springs buckle out of
    # plane (negative eigenvalues); zero modes are |lambda| <= threshold, never the negative ones
    lat = lattices.random(5, 5, seed=1)
    r = floppy_modes(springfem.Model(lat), flat_start(lat, 0.0))
    assert r.n_negative > 0 and np.all(r.eigenvalues[:r.n_negative] < -r.threshold)
    zero = r.eigenvalues[r.n_negative:r.n_negative + r.n_zero]
    assert np.all(np.abs(zero) <= r.threshold)
    # not an equilibrium (in-plane forces): only the 3 translations stay zero modes, since
    # H (w x x) = -(w x g) terms make rotations zero modes only where the gradient vanishes
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (3, 3, 0)
    lat, x = relaxed("random", 6, 1e-2)
    assert floppy_modes(springfem.Model(lat), x).n_negative == 0


def test_lowest_modes_checks_its_arguments():
    H = sp.identity(5, format="csr")
    for kw in ({}, {"k": 2, "tol": 0.1}, {"k": 0}, {"k": 6}, {"tol": 0.1, "n_above": -1}):
        with pytest.raises(ValueError):
            lowest_modes(H, **kw)
    with pytest.raises(ValueError, match="rel_tol"):
        floppy_modes(springfem.Model(lattices.equilateral(3, 3)), np.zeros((9, 3)), rel_tol=2)


@pytest.mark.parametrize("n", [5, 200])
def test_largest_eigenvalue_matches_dense_eigvalsh(n):
    # dense path below 17 rows, Lanczos above; the reference is LAPACK on the dense matrix
    rng = np.random.default_rng(n)
    A = sp.random(n, n, density=0.05, random_state=rng) + sp.eye(n)
    H = (A + A.T).tocsr()
    assert largest_eigenvalue(H) == pytest.approx(la.eigvalsh(H.toarray())[-1], rel=1e-8)
