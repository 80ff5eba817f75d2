"""Element Hessians projected onto the positive semidefinite cone, against Higham's polar form.

The nearest positive semidefinite matrix to a symmetric ``A`` in the Frobenius norm is
``(A + P) / 2`` with ``A = U P`` its polar decomposition (Higham 1988): an independent route
to the eigenvalue clipping of :func:`springfem.elements.projection.project_psd`, used here
element by element in plain loops.
"""

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp

import springfem
from springfem.elements import bars, hinges
from springfem.elements.projection import project_psd
from springfem.energy.constraints import Constraints
from springfem.energy.problem import Problem
from springfem.solvers.starts import flat_start


def _nearest_psd(A):
    """Higham's nearest positive semidefinite matrix, (A + P) / 2 with A = U P."""
    _, P = scipy.linalg.polar(A)
    return 0.5 * (A + P)


def test_projection_is_highams_nearest_psd_matrix():
    rng = np.random.default_rng(0)
    B = rng.standard_normal((20, 12, 12))
    A = B + B.transpose(0, 2, 1)
    P = project_psd(A)
    for a, p in zip(A, P):
        np.testing.assert_allclose(p, _nearest_psd(a), atol=1e-12 * np.abs(a).max())
        assert np.linalg.eigvalsh(p)[0] > -1e-12 * np.abs(a).max()
    # already semidefinite: unchanged
    S = B @ B.transpose(0, 2, 1)
    np.testing.assert_allclose(project_psd(S), S, atol=1e-12 * np.abs(S).max())


@pytest.mark.parametrize("stretch", [0.5, 0.999999, 1.0, 1.3])
def test_bar_closed_form_is_the_projection(stretch):
    rng = np.random.default_rng(1)
    a = rng.standard_normal((8, 3))
    u = rng.standard_normal((8, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    rest = rng.uniform(0.5, 2.0, 8)
    x = np.stack([a, a + stretch * rest[:, None] * u], axis=1)
    k = rng.uniform(0.5, 3.0, 8)
    e, g, H = bars.evaluate(x, k, rest)
    e2, g2, P = bars.evaluate(x, k, rest, psd=True)
    np.testing.assert_array_equal(e, e2)
    np.testing.assert_array_equal(g, g2)
    for h, p, kk in zip(H, P, k):
        np.testing.assert_allclose(p, _nearest_psd(h), atol=1e-12 * kk)
    if stretch >= 1.0:  # stretched bars are semidefinite already
        np.testing.assert_allclose(P, H, atol=1e-14)


def _dense_projected(model, x, hinges_too=True):
    """The projected Hessian by a loop over elements: each one's dense Hessian, Higham's
    projection (of the hinges too, or not), added into a dense matrix."""
    N = model.n_nodes
    P = np.zeros((3 * N, 3 * N))
    lat = model.lattice
    for i, (a, b) in enumerate(lat.springs):
        He = bars.evaluate(x[[a, b]][None], lat.stiffness[i], lat.rest_length[i])[2][0]
        dofs = np.concatenate([3 * a + np.arange(3), 3 * b + np.arange(3)])
        P[np.ix_(dofs, dofs)] += _nearest_psd(He)
    for h in lat.hinges():
        He = hinges.paper_evaluate(x[h][None], model.C)[2][0]
        dofs = (3 * h[:, None] + np.arange(3)).ravel()
        P[np.ix_(dofs, dofs)] += _nearest_psd(He) if hinges_too else He
    return P


def test_model_projected_hessian_against_an_element_loop():
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(4, 4, seed=3))
    model = springfem.Model(lat, bending="paper")
    rng = np.random.default_rng(2)
    x = lat.points + 0.2 * rng.standard_normal(lat.points.shape)  # bars compressed and stretched
    P = model.projected_hessian(x).toarray()
    np.testing.assert_allclose(P, _dense_projected(model, x), atol=1e-12)
    np.testing.assert_allclose(model.projected_hessian(x, "bars").toarray(),
                               _dense_projected(model, x, hinges_too=False), atol=1e-12)
    with pytest.raises(ValueError, match="which"):
        model.projected_hessian(x, "hinges")
    H = model.hessian(x).toarray()
    assert np.linalg.eigvalsh(H)[0] < -1e-3  # the true Hessian is indefinite there
    assert np.linalg.eigvalsh(P)[0] > -1e-12  # the projected one is not
    # the same pattern as the Hessian: a drop-in matrix for the factor
    Hs, Ps = model.hessian(x), model.projected_hessian(x)
    assert (Hs.indptr == Ps.indptr).all() and (Hs.indices == Ps.indices).all()


def test_projected_hessian_equals_the_hessian_of_a_stretched_truss():
    lat = springfem.lattices.equilateral(4, 4)
    model = springfem.Model(lat)
    x = 1.1 * lat.points  # every bar stretched by 10 %: every element semidefinite
    np.testing.assert_allclose(model.projected_hessian(x).toarray(),
                               model.hessian(x).toarray(), atol=1e-14)


@pytest.mark.parametrize("kind", ["fixed", "planes"])
def test_reduced_projected_hessian_is_t_p_t(kind):
    lat = springfem.lattices.random(4, 4, seed=0)
    model = springfem.Model(lat, bending="paper")
    x = flat_start(lat, 0.1, seed=1)
    c = (Constraints(fixed=[0, 5]) if kind == "fixed"
         else Constraints(fixed=[0], planes={3: [0.0, 0.0, 1.0], 7: [1.0, 0.0, 0.0]}))
    problem = Problem(model, x, c)
    u = np.random.default_rng(0).standard_normal(problem.n) * 1e-2
    T = problem.basis()
    want = (T.T @ model.projected_hessian(problem.full(u)) @ T).toarray()
    got = problem.projected_hessian(u)
    assert sp.issparse(got)
    np.testing.assert_allclose(got.toarray(), want, atol=1e-13)
