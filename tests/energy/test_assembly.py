"""Global assembly: against a slow reference loop, finite differences, invariances."""

import numpy as np
import pytest
import scipy.sparse as sp

import springfem
from springfem.elements import bars, hinges
from springfem.energy import assembly
from springfem.energy.constraints import Constraints
from springfem.energy.problem import Problem


def _sheet(rows=5, cols=6, seed=0, amp=0.2):
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(rows, cols, seed=seed))
    rng = np.random.default_rng(seed)
    x = lat.points + amp * rng.standard_normal(lat.points.shape)
    return lat, x


def _reference(model, x):
    """E, g, H by a plain Python loop over elements, dense."""
    N = model.n_nodes
    E, g, H = 0.0, np.zeros(3 * N), np.zeros((3 * N, 3 * N))
    for t in model.terms:
        for e in range(t.n_elem):
            args = [a if a.ndim == 0 else a[e:e + 1] for a in t.args]
            ee, ge, He = t.kernel(x[t.nodes[e]][None], *args, order=2, **t.kwargs)
            dofs = (3 * t.nodes[e][:, None] + np.arange(3)).ravel()
            E += ee[0]
            g[dofs] += ge[0]
            if He is not None:
                H[np.ix_(dofs, dofs)] += He[0]
    return E, g, H


@pytest.mark.parametrize("bending", [None, "paper", "dihedral"])
def test_assembly_matches_reference_loop(bending):
    lat, x = _sheet()
    model = springfem.Model(lat, bending=bending, C=0.01, k_theta=0.05)
    E, g, H = model.evaluate(x)
    E0, g0, H0 = _reference(model, x)
    assert E == pytest.approx(E0, rel=1e-13)
    np.testing.assert_allclose(g, g0, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(H.toarray(), H0, rtol=1e-12, atol=1e-13)


def test_hessian_is_finite_difference_of_gradient():
    lat, x = _sheet(6, 6, seed=1, amp=0.1)
    model = springfem.Model(lat, bending="paper", C=0.02)
    H = model.hessian(x).toarray()
    h = 1e-6
    rng = np.random.default_rng(3)
    for _ in range(5):
        v = rng.standard_normal(x.size)
        fd = (model.gradient(x.ravel() + h * v) - model.gradient(x.ravel() - h * v)) / (2 * h)
        np.testing.assert_allclose(H @ v, fd, rtol=1e-6, atol=1e-7 * np.abs(fd).max())


def test_gradient_is_finite_difference_of_energy():
    lat, x = _sheet(4, 4, seed=2, amp=0.1)
    model = springfem.Model(lat, bending="dihedral", k_theta=0.1)
    g = model.gradient(x)
    h = 1e-6
    idx = np.arange(0, x.size, 5)
    fd = []
    for i in idx:
        xp, xm = x.ravel().copy(), x.ravel().copy()
        xp[i] += h
        xm[i] -= h
        fd.append((model.energy(xp) - model.energy(xm)) / (2 * h))
    np.testing.assert_allclose(g[idx], fd, rtol=1e-6, atol=1e-8)


def test_energy_invariant_under_rigid_motion():
    lat, x = _sheet(5, 5, seed=4)
    model = springfem.Model(lat, bending="paper")
    q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((3, 3)))
    q *= np.sign(np.linalg.det(q))
    y = x @ q.T + np.array([3.0, -2.0, 7.0])
    assert model.energy(y) == pytest.approx(model.energy(x), rel=1e-12)
    # Forces balance: zero net force and torque.
    g = model.gradient(x).reshape(-1, 3)
    assert np.abs(g.sum(axis=0)).max() < 1e-12
    assert np.abs(np.cross(x, g).sum(axis=0)).max() < 1e-11


def test_pattern_symmetric_sorted_with_diagonal():
    lat, x = _sheet(4, 5)
    model = springfem.Model(lat, bending="paper")
    H = model.hessian(x)
    assert H.has_sorted_indices
    assert abs(H - H.T).max() < 1e-14
    a = model.assembler
    rows = np.repeat(np.arange(H.shape[0]), np.diff(H.indptr))
    np.testing.assert_array_equal(rows[a.diagonal], np.arange(H.shape[0]))
    np.testing.assert_array_equal(H.indices[a.diagonal], np.arange(H.shape[0]))


def test_chunked_evaluation_equals_single_chunk(monkeypatch):
    lat, x = _sheet(6, 7)
    model = springfem.Model(lat, bending="paper")
    E, g, H = model.evaluate(x)
    monkeypatch.setattr(assembly, "CHUNK_ENTRIES", 300)
    E2, g2, H2 = model.evaluate(x)
    assert E2 == pytest.approx(E, rel=1e-13)
    np.testing.assert_allclose(g2, g, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(H2.data, H.data, rtol=1e-12, atol=1e-14)


def test_orders_pay_only_for_what_is_asked():
    lat, x = _sheet(3, 3)
    model = springfem.Model(lat)
    E, g, H = model.evaluate(x, 0)
    assert g is None and H is None
    E1, g1, H1 = model.evaluate(x, 1)
    assert H1 is None and E1 == E
    assert [t.name for t in model.terms] == ["bars"]
    assert model.n_hinges == 0


def test_bad_positions_rejected():
    lat, x = _sheet(3, 3)
    model = springfem.Model(lat)
    with pytest.raises(ValueError, match="shape"):
        model.energy(x[:-1])
    x = x.copy()
    x[4, 1] = np.nan
    with pytest.raises(ValueError, match="nodes \\[4\\]"):
        model.energy(x)


def test_degenerate_bar_named_globally():
    lat = springfem.lattices.equilateral(3, 3)
    x = lat.points.copy()
    x[1] = x[0]
    with pytest.raises(ValueError, match="bars: 1 degenerate element.*element indices \\[0\\]"):
        springfem.Model(lat).energy(x)


def test_problem_reduction_selects_and_projects():
    lat, x = _sheet(4, 4)
    model = springfem.Model(lat, bending="paper")
    E, g, H = model.evaluate(x)
    c = Constraints(fixed=[0, 3], lines={5: [1.0, 1.0, 0.0]}, planes={10: [0.0, 0.0, 1.0]})
    prob = Problem(model, x, c)
    assert prob.n == 3 * lat.n_nodes - 6 - 2 - 1
    u = np.random.default_rng(0).standard_normal(prob.n) * 0.01
    xu = prob.full(u)
    np.testing.assert_array_equal(xu[[0, 3]], x[[0, 3]])
    d5 = xu[5] - x[5]
    assert abs(d5[0] - d5[1]) < 1e-15 and d5[2] == 0
    assert xu[10, 2] == x[10, 2]
    Er, gr, Hr = prob.evaluate(u)
    _, gf, Hf = model.evaluate(xu)
    T = prob._T
    np.testing.assert_allclose(gr, T.T @ gf, atol=1e-14)
    np.testing.assert_allclose(Hr.toarray(), (T.T @ Hf @ T).toarray(), atol=1e-13)
    sel = Problem(model, x, Constraints(fixed=[0, 1, 2]))
    _, gs, Hs = sel.evaluate(np.zeros(sel.n))
    np.testing.assert_array_equal(gs, g[9:])
    np.testing.assert_array_equal(Hs.toarray(), H.toarray()[9:, 9:])


def test_kernels_are_the_element_modules():
    lat, _ = _sheet(3, 3)
    model = springfem.Model(lat, bending="paper")
    assert model.terms[0].kernel is bars.evaluate
    assert model.terms[1].kernel is hinges.paper_evaluate
    assert sp.issparse(model.hessian(lat.points))


def test_threaded_assembly_is_bitwise_serial(monkeypatch):
    lat, x = _sheet(7, 7)
    model = springfem.Model(lat, bending="paper")
    monkeypatch.setattr(assembly, "CHUNK_ENTRIES", 2000)  # many chunks
    monkeypatch.setattr(assembly, "THREADED_MIN_ELEMENTS", 0)
    monkeypatch.setenv("SPRINGFEM_THREADS", "1")
    E1, g1, H1 = model.evaluate(x)
    monkeypatch.setenv("SPRINGFEM_THREADS", "3")
    E3, g3, H3 = model.evaluate(x)
    assert E1 == E3
    np.testing.assert_array_equal(g1, g3)
    np.testing.assert_array_equal(H1.data, H3.data)


def test_cached_scatter_equals_recomputed_positions(monkeypatch):
    # Small sheets keep each chunk's scatter as a sparse matrix; large ones recompute the
    # positions at every evaluation. Both must give the same Hessian, at every evaluation.
    lat, x = _sheet(6, 7)
    cached = springfem.Model(lat, bending="paper")
    monkeypatch.setattr(assembly, "SCATTER_CACHE_ENTRIES", 0)
    recomputed = springfem.Model(lat, bending="paper")
    assert cached.assembler._cache_scatter and not recomputed.assembler._cache_scatter
    rng = np.random.default_rng(3)
    for _ in range(2):  # the first evaluation builds the cache, the second uses it
        y = x + 0.05 * rng.standard_normal(x.shape)
        H1, H2 = cached.hessian(y), recomputed.hessian(y)
        np.testing.assert_allclose(H1.data, H2.data, rtol=1e-13, atol=1e-14)
        np.testing.assert_array_equal(H1.indices, H2.indices)
    assert recomputed.assembler._scatter == {}
