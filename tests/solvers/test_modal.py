"""Deflated lowest eigenpairs: shift-invert and LOBPCG against dense eigh of the projected
matrix, clusters of floppy modes, a shift inside the spectrum, bad input."""

from functools import lru_cache

import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import springfem
from springfem import lattices
from springfem.solvers import linalg
from springfem.solvers.modal import deflated_lowest
from springfem.solvers.starts import flat_start

BACKENDS = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])


@lru_cache
def relaxed_hessian(bending, rows=7):
    """A random sheet relaxed from flat + 1e-2 noise: Hessian (CSR) and analytic rigid motions.

    The rigid motions are built here, not by the library: translations, and rotations
    ``e_c x (x - centroid)``, orthonormalised by QR.
    """
    lat = lattices.random(rows, rows, seed=1)
    model = springfem.Model(lat, bending=bending)
    res = springfem.relax(model, flat_start(lat, 1e-2, 0), gtol=1e-12)
    assert res.converged
    x = res.x
    c = x - x.mean(axis=0)
    cols = [np.tile(np.eye(3)[a], len(x)) for a in range(3)]
    cols += [np.cross(np.eye(3)[a], c).ravel() for a in range(3)]
    R = np.linalg.qr(np.stack(cols, axis=1))[0]
    return model.hessian(x), R


def projected_reference(H, R, k):
    """Dense numpy eigh of H on the orthogonal complement of R: lowest k (w, V)."""
    Q = la.null_space(R.T)
    w, Y = np.linalg.eigh(Q.T @ H.toarray() @ Q)
    return w[:k], Q @ Y[:, :k]


def assert_matches(r, w_ref, V_ref, rtol=1e-8, angle=1e-6):
    np.testing.assert_allclose(r.eigenvalues, w_ref, rtol=rtol, atol=0)
    assert np.max(la.subspace_angles(r.vectors, V_ref)) < angle


@pytest.mark.parametrize("backend", BACKENDS)
def test_shift_invert_matches_dense_eigh_with_rigid_motions_projected_out(backend):
    # paper bending: the 6 rigid motions are exact zero modes, then distinct soft modes
    H, R = relaxed_hessian("paper")
    w_ref, V_ref = projected_reference(H, R, 12)
    assert w_ref[0] > 1e-6 and np.all(np.diff(w_ref) > 1e-3 * w_ref[0])
    r = deflated_lowest(H, 12, R, method="shift-invert", backend=backend)
    assert (r.method, r.backend) == ("shift-invert", backend) and r.sigma < 0
    assert_matches(r, w_ref, V_ref)
    for j in range(12):  # each vector on its own (distinct eigenvalues)
        assert la.subspace_angles(r.vectors[:, [j]], V_ref[:, [j]])[0] < 1e-6
    assert np.max(np.abs(R.T @ r.vectors)) < 1e-9


def test_lobpcg_matches_dense_eigh_with_rigid_motions_projected_out():
    H, R = relaxed_hessian("paper")
    w_ref, V_ref = projected_reference(H, R, 8)
    r = deflated_lowest(H, 8, R, method="lobpcg", tol=1e-10)
    assert (r.method, r.backend) == ("lobpcg", "pyamg") and r.iterations > 1
    assert_matches(r, w_ref, V_ref)
    assert np.max(np.abs(R.T @ r.vectors)) < 1e-12
    plain = deflated_lowest(H, 8, R, method="lobpcg", tol=1e-10, preconditioner="none",
                            maxiter=5000)
    np.testing.assert_allclose(plain.eigenvalues, w_ref, rtol=1e-8, atol=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_shift_invert_finds_every_floppy_mode_of_a_cluster(backend):
    # springs only: 6 rigid and 17 floppy zero modes (3N - S - 6), then a gap
    H, R = relaxed_hessian(None, rows=6)
    Q = la.null_space(R.T)
    w_all = np.linalg.eigvalsh(Q.T @ H.toarray() @ Q)
    lam_max = w_all[-1]
    assert np.sum(np.abs(w_all) <= 1e-8 * lam_max) == 17
    r = deflated_lowest(H, 20, R, method="shift-invert", backend=backend)
    np.testing.assert_allclose(r.eigenvalues[:17], 0.0, atol=1e-10 * lam_max)
    np.testing.assert_allclose(r.eigenvalues[17:], w_all[17:20], rtol=1e-8)
    np.testing.assert_allclose(r.vectors.T @ r.vectors, np.eye(20), atol=1e-10)
    assert np.max(np.abs(H @ r.vectors - r.vectors * r.eigenvalues)) < 1e-9 * lam_max


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_shift_inside_the_spectrum_gives_the_nearest_eigenpairs(backend):
    H, R = relaxed_hessian("paper")
    w_all, V_all = projected_reference(H, R, 40)
    sigma = 0.5 * (w_all[20] + w_all[21])
    r = deflated_lowest(H, 4, R, method="shift-invert", sigma=sigma, backend=backend)
    assert r.backend == "superlu" and r.sigma == sigma  # H - sigma I is indefinite
    nearest = np.sort(np.argsort(np.abs(w_all - sigma))[:4])
    np.testing.assert_allclose(r.eigenvalues, w_all[nearest], rtol=1e-8)
    assert np.max(la.subspace_angles(r.vectors, V_all[:, nearest])) < 1e-6


def test_without_a_deflation_basis_the_rigid_zero_modes_come_first():
    H, R = relaxed_hessian("paper")
    w = np.linalg.eigvalsh(H.toarray())
    r = deflated_lowest(H, 8, method="shift-invert", backend="scipy")
    np.testing.assert_allclose(r.eigenvalues[6:], w[6:8], rtol=1e-8)
    assert np.max(la.subspace_angles(r.vectors[:, :6], R)) < 1e-6


def test_dense_method_and_bad_input():
    H = sp.diags(np.arange(10.0)).tocsr()
    R = np.eye(10)[:, :2]
    np.testing.assert_allclose(deflated_lowest(H, 3, R, method="dense").eigenvalues,
                               [2.0, 3.0, 4.0])
    with pytest.raises(ValueError, match=r"k must lie in \[1, 8\]"):
        deflated_lowest(H, 9, R)
    with pytest.raises(ValueError, match="method must be one of"):
        deflated_lowest(H, 2, R, method="arnoldi")
    with pytest.raises(ValueError, match="use method='dense'"):
        deflated_lowest(H, 7, R, method="shift-invert")


def test_lobpcg_takes_a_factor_as_preconditioner():
    # the factor of H + 1e-8 g I (what a lagged factor of an earlier Hessian approximates)
    # preconditions LOBPCG at least as well as AMG, and gives the same eigenpairs
    H, R = relaxed_hessian("paper")
    n = H.shape[0]
    lu = spla.splu((H + 1e-8 * abs(H).sum(axis=1).max() * sp.identity(n)).tocsc())
    factor = spla.LinearOperator((n, n), matvec=lu.solve, matmat=lu.solve, dtype=float)
    w_ref, V_ref = projected_reference(H, R, 8)
    amg = deflated_lowest(H, 8, R, method="lobpcg", tol=1e-10)
    r = deflated_lowest(H, 8, R, method="lobpcg", tol=1e-10, preconditioner=factor)
    assert r.backend == "given" and r.iterations <= amg.iterations
    assert_matches(r, w_ref, V_ref)
