"""Krylov backend: PCG against a direct solve, definiteness tests, hierarchy reuse, Steihaug."""

from functools import lru_cache

import numpy as np
import pyamg
import pytest
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from networks import clamped_network, extremes, network, rhs, spring_hessian

import springfem
from springfem.solvers.krylov import KrylovFactor, rigid_body_modes
from springfem.solvers.linalg import NotPositiveDefinite


def _elasticity(n):
    A, _ = pyamg.gallery.linear_elasticity((n, n), format="bsr")
    return sp.csr_matrix(A)


@lru_cache
def _matrix(kind):
    if kind == "network":
        return clamped_network()[0]
    if kind == "elasticity-misaligned":  # 2-D blocks read as 3 x 3 blocks: 288 unknowns
        return _elasticity(12)
    return _elasticity(11)  # 242 unknowns: scalar AMG


@lru_cache
def _spectrum(kind):
    return la.eigvalsh(_matrix(kind).toarray())


# -- KrylovFactor --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["network", "elasticity-misaligned", "elasticity-scalar"])
def test_factor_solves_spd_system_to_tolerance(kind):
    A = _matrix(kind)
    b = rhs(A.shape[0])
    f = KrylovFactor(cg_tol=1e-10)
    f.factor(A)
    x = f.solve(b)
    ref = spla.spsolve(A.tocsc(), b)
    assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)
    assert np.linalg.norm(x - ref) <= 1e-6 * np.linalg.norm(ref)
    assert f.last_converged and 0 < f.last_cg_iterations < 300
    assert (f.nfactor, f.nanalyze) == (1, 1)


def test_factor_applies_the_shift():
    A = _matrix("network")
    b = rhs(A.shape[0])
    f = KrylovFactor(cg_tol=1e-12)
    f.factor(A, shift=0.3)
    x = f.solve(b)
    ref = spla.spsolve((A + 0.3 * sp.identity(A.shape[0])).tocsc(), b)
    assert np.linalg.norm(x - ref) <= 1e-9 * np.linalg.norm(ref)


def test_factor_solves_several_right_hand_sides():
    A = _matrix("network")
    Bm = np.column_stack([rhs(A.shape[0], s) for s in range(3)])
    f = KrylovFactor()
    f.factor(A)
    X = f.solve(Bm)
    assert X.shape == Bm.shape
    assert np.linalg.norm(A @ X - Bm) <= 1e-9 * np.linalg.norm(Bm)


@pytest.mark.parametrize("kind", ["network", "elasticity-scalar"])
def test_indefinite_matrix_raises(kind):
    A = _matrix(kind)
    lo, second, hi = extremes(_spectrum(kind))
    b = rhs(A.shape[0])
    for shift in (-(lo + 0.3 * (hi - lo)), -0.5 * (lo + second)):  # many / one negative
        f = KrylovFactor()
        with pytest.raises(NotPositiveDefinite):
            f.factor(A, shift)
            f.solve(b)


def test_barely_positive_definite_matrix_does_not_raise():
    A = _matrix("network")
    lo = _spectrum("network")[0]
    f = KrylovFactor(cg_tol=1e-8)
    f.factor(A, -0.9 * lo)  # smallest eigenvalue 0.1 lo > 0: condition number x10
    b = rhs(A.shape[0])
    x = f.solve(b)
    assert np.linalg.norm(A @ x - 0.9 * lo * x - b) <= 1e-8 * np.linalg.norm(b)


def test_hierarchy_reused_for_same_pattern_and_small_change():
    A = _matrix("network")
    b = rhs(A.shape[0])
    f = KrylovFactor()
    f.factor(A)
    f.solve(b)
    A2 = A.copy()
    A2.data *= 1 + 0.01 * np.random.default_rng(3).uniform(-1, 1, A2.nnz)
    A2 = (0.5 * (A2 + A2.T)).tocsr()
    for A_new, shift in ((A, 1e-3), (A2, 0.0)):
        f.factor(A_new, shift)
        assert f.last_reused
        x = f.solve(b)
        assert np.linalg.norm(A_new @ x + shift * x - b) <= 1e-10 * np.linalg.norm(b)
    assert (f.nfactor, f.nanalyze) == (3, 1)
    f.factor(A, 100.0 * A.diagonal().max())  # large change: full setup
    assert (f.nfactor, f.nanalyze, f.last_reused) == (4, 2, False)
    f.factor(_matrix("elasticity-misaligned"))  # new pattern: full setup
    assert f.nanalyze == 3


def test_reuse_can_be_disabled():
    A = _matrix("network")
    f = KrylovFactor(reuse_tol=0.0)
    f.factor(A)
    f.factor(A)
    assert f.nanalyze == 2


def test_iteration_limit_returns_best_iterate_without_raising():
    # Best in the energy norm of the error, which CG minimises: phi(x) = 1/2 x.A x - b.x
    # decreases with every iteration (the residual norm need not).
    A = _matrix("network")
    b = rhs(A.shape[0])
    phi = []
    for maxiter in (1, 2, 3):
        f = KrylovFactor(cg_tol=1e-14, cg_maxiter=maxiter)
        f.factor(A)
        x = f.solve(b)
        assert not f.last_converged and f.last_cg_iterations == maxiter
        res = np.linalg.norm(A @ x - b) / np.linalg.norm(b)
        assert res == pytest.approx(f.last_residual, rel=1e-12)
        phi.append(0.5 * x @ (A @ x) - b @ x)
    assert 0 > phi[0] > phi[1] > phi[2]


def test_rigid_body_modes_span_the_null_space_of_a_free_network():
    x, springs = network((4, 4, 3))
    H = spring_hessian(x, springs)
    B = rigid_body_modes(x)
    assert np.linalg.norm(H @ B) <= 1e-12 * np.linalg.norm(B)
    assert np.linalg.matrix_rank(B) == 6
    free = np.arange(3, 3 * len(x))
    assert np.array_equal(rigid_body_modes(x, free), B[free])


@pytest.mark.slow
def test_rigid_body_modes_reduce_iterations_on_a_thin_plate():
    H, x, free = clamped_network((24, 24, 2), seed=2)
    b = rhs(H.shape[0])
    its = {}
    for name, B in (("translations", None), ("rigid", rigid_body_modes(x, free))):
        f = KrylovFactor(near_null=B)
        f.factor(H)
        f.solve(b)
        assert f.last_converged
        its[name] = f.last_cg_iterations
    assert its["rigid"] < its["translations"]


# -- end to end ----------------------------------------------------------------------------


def _kabsch(X, Y):
    """X rigidly moved onto Y (least squares, proper rotation)."""
    Xc, Yc = X - X.mean(0), Y - Y.mean(0)
    U, _, Vt = np.linalg.svd(Xc.T @ Yc)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return Xc @ (U @ D @ Vt) + Y.mean(0)


@pytest.fixture(scope="module")
def sheet():
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(8, 8, seed=0))
    model = springfem.Model(lat, bending="paper")
    x0 = np.array(lat.points, dtype=float)
    x0[:, 2] += 1e-3 * np.random.default_rng(0).standard_normal(len(x0))
    return model, x0


needs_cholmod = pytest.mark.skipif(not springfem.solvers.linalg.have_cholmod(),
                                   reason="scikit-sparse (CHOLMOD) not installed")


def _relax_both(model, x0, method):
    out = {}
    for backend in ("cholmod", "krylov"):
        res = springfem.relax(model, x0, method=method, backend=backend, gtol=1e-8)
        assert res.converged and res.grad_norm <= 1e-8, (method, backend, res.message)
        out[backend] = res
    return out


@pytest.mark.slow
@needs_cholmod
def test_flow_krylov_and_cholmod_reach_the_same_minimum(sheet):
    model, x0 = sheet
    res = _relax_both(model, x0, "flow")
    X, Y = res["cholmod"].x, res["krylov"].x
    assert np.max(np.abs(_kabsch(X, Y) - Y)) <= 1e-6
    assert res["krylov"].energy == pytest.approx(res["cholmod"].energy, rel=1e-10)


@pytest.mark.slow
@needs_cholmod
def test_newton_krylov_and_cholmod_reach_the_same_minimum_from_its_basin(sheet):
    model, x0 = sheet
    # the flow's end, polished: a flow stopped at a loose gtol can sit gtol / lambda_soft
    # (1e-4 a here) from the minimum along the softest mode
    xmin = springfem.relax(model, x0, method="flow", backend="cholmod", gtol=1e-8).x
    xmin = springfem.relax(model, xmin, method="newton", backend="cholmod", gtol=1e-12).x
    start = xmin + 1e-3 * np.random.default_rng(1).standard_normal(xmin.shape)
    res = _relax_both(model, start, "newton")
    X, Y = res["cholmod"].x, res["krylov"].x
    assert np.max(np.abs(_kabsch(X, Y) - Y)) <= 1e-6
    assert np.max(np.abs(_kabsch(xmin, Y) - Y)) <= 1e-6


@needs_cholmod
def test_newton_krylov_converges_from_the_flat_saddle(sheet):
    model, x0 = sheet
    res = _relax_both(model, x0, "newton")
    # Both leave the saddle downhill, not necessarily into the same minimum.
    assert res["krylov"].energy < model.energy(x0)


def test_flow_basin_test_treats_a_cg_curvature_failure_as_indefinite():
    from springfem.solvers.flow import _in_basin

    A = _matrix("network")
    lo, second, _ = extremes(_spectrum("network"))
    H = (A - 0.5 * (lo + second) * sp.identity(A.shape[0])).tocsr()  # one negative eigenvalue
    f = KrylovFactor()
    try:
        f.factor(H)
    except NotPositiveDefinite:
        pytest.fail("the factor itself saw the negative eigenvalue: the test needs another H")
    assert _in_basin(f, H, rhs(H.shape[0]), 1.0, 1e9) is False
