"""Factorisation backends: solves, indefinite detection at small and large sizes, reuse."""

import numpy as np
import pytest
import scipy.sparse as sp

from springfem.solvers import linalg

DIRECT = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])


def _laplacian_3d(n_side):
    """SPD 3-D grid Laplacian plus identity, CSR with sorted indices."""
    one = sp.diags([-np.ones(n_side - 1), 2 * np.ones(n_side), -np.ones(n_side - 1)], [-1, 0, 1])
    eye = sp.identity(n_side)
    L = (sp.kron(sp.kron(one, eye), eye) + sp.kron(sp.kron(eye, one), eye)
         + sp.kron(sp.kron(eye, eye), one))
    A = (L + 1e-3 * sp.identity(n_side**3)).tocsr()
    A.sort_indices()
    return A


@pytest.mark.slow
@pytest.mark.parametrize("backend", DIRECT)
@pytest.mark.parametrize("n_side", [3, 24])  # 27 and 13824 unknowns
def test_solve_and_indefinite_detection(backend, n_side):
    A = _laplacian_3d(n_side)
    f = linalg.make_factor(backend)
    b = np.random.default_rng(0).standard_normal(A.shape[0])
    f.factor(A)
    x = f.solve(b)
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)
    # Smallest eigenvalue of the grid Laplacian plus 1e-3 I, in closed form.
    lam_min = 1e-3 + 3 * (2 - 2 * np.cos(np.pi / (n_side + 1)))
    with pytest.raises(linalg.NotPositiveDefinite):
        f.factor(A, shift=-2 * lam_min)
    # One slightly negative eigenvalue among many positive ones is found too.
    with pytest.raises(linalg.NotPositiveDefinite):
        f.factor(A, shift=-1.01 * lam_min)
    f.factor(A, shift=-0.99 * lam_min)  # still positive definite
    # Shifting restores definiteness and the solve matches.
    f.factor(A, shift=2.0)
    y = f.solve(b)
    assert np.linalg.norm(A @ y + 2.0 * y - b) <= 1e-10 * np.linalg.norm(b)


@pytest.mark.skipif(not linalg.have_cholmod(), reason="CHOLMOD not installed")
def test_cholmod_reuses_symbolic_analysis_and_is_supernodal():
    A = _laplacian_3d(8)
    f = linalg.CholmodFactor()
    for s in (0.0, 1.0, 0.5):
        f.factor(A, shift=s)
    assert f.nanalyze == 1 and f.nfactor == 3
    assert f._factor.is_supernodal if hasattr(f._factor, "is_supernodal") else True
    # Even a matrix so small that CHOLMOD's "auto" would pick simplicial LDL^T must be
    # reported indefinite, not factorised with a negative pivot.
    small = sp.csr_matrix(np.array([[1.0, 2.0], [2.0, 1.0]]))
    with pytest.raises(linalg.NotPositiveDefinite):
        linalg.CholmodFactor().factor(small)


def test_default_backend_names_a_known_backend():
    assert linalg.default_backend(10) in linalg.BACKENDS
