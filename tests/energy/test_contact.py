"""Contact repulsion between non-bonded nodes, and surface self-intersection."""

import itertools

import numpy as np
import pytest

import springfem
from springfem.analysis.intersection import intersecting_pairs, self_intersects
from springfem.elements import DegenerateElementError
from springfem.energy.contact import Contact, contact_kernel, pair_energy
from springfem.protocols import goals
from springfem.protocols.springback import CONTACT_RANGE
from springfem.solvers.relaxation import relax


def _fd(x, k, r_c, h=1e-6):
    """Central differences of the pair kernel's energy (-> gradient) and gradient (-> H)."""
    e, g, H = contact_kernel(x, k, r_c=r_c, order=2)
    gf = np.zeros_like(g)
    Hf = np.zeros_like(H)
    for c in range(6):
        dx = np.zeros_like(x)
        dx[:, c // 3, c % 3] = h
        ep, gp, _ = contact_kernel(x + dx, k, r_c=r_c, order=2)
        em, gm, _ = contact_kernel(x - dx, k, r_c=r_c, order=2)
        gf[:, c] = (ep - em) / (2 * h)
        Hf[:, :, c] = (gp - gm) / (2 * h)
    return e, g, H, gf, Hf


def _pairs_at(r, rng):
    """Pairs at distances ``r`` in random directions, random positions, shape (n, 2, 3)."""
    u = rng.standard_normal((len(r), 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    x0 = rng.standard_normal((len(r), 3))
    return np.stack([x0, x0 + r[:, None] * u], axis=1)


def test_pair_energy_closed_form():
    # E = k (r_c - r)^3 / (3 r_c): at contact k r_c^2 / 3, force k r_c, stiffness 2 k.
    r_c, k = 0.9, 7.0
    assert pair_energy(0.0, r_c, k) == pytest.approx(k * r_c**2 / 3)
    assert pair_energy(r_c, r_c, k) == 0.0 and pair_energy(2.0, r_c, k) == 0.0
    r = np.array([0.1, 0.45, 0.8])
    x = _pairs_at(r, np.random.default_rng(0))
    e, g, H = contact_kernel(x, k, r_c=r_c, order=2)
    np.testing.assert_allclose(e, k * (r_c - r) ** 3 / (3 * r_c), rtol=1e-13)
    force = np.linalg.norm(g[:, 3:], axis=1)
    np.testing.assert_allclose(force, k * (r_c - r) ** 2 / r_c, rtol=1e-12)
    # Along the pair axis the stiffness is E'' = 2 k (r_c - r) / r_c.
    u = (x[:, 1] - x[:, 0]) / r[:, None]
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", u, H[:, 3:, 3:], u),
                               2 * k * (r_c - r) / r_c, rtol=1e-12)


def test_kernel_derivatives_random_and_nasty():
    rng = np.random.default_rng(1)
    r_c = 0.5
    r = np.concatenate([rng.uniform(0.01, 0.7, 40),           # random, some out of range
                        r_c * (1 + np.array([-1e-4, -1e-5, 1e-5])),  # right at the cutoff
                        [1e-4, 1e-3]])                        # nearly coincident
    x = _pairs_at(r, rng)
    k = rng.uniform(0.5, 2.0, len(r))
    e, g, H, gf, Hf = _fd(x, k, r_c, h=1e-7)
    np.testing.assert_allclose(g, gf, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(H, Hf, rtol=1e-4, atol=1e-6 * np.abs(H).max())
    assert np.all(e[r >= r_c] == 0) and np.all(g[r >= r_c] == 0) and np.all(H[r >= r_c] == 0)
    # C2 at the cutoff: energy, force and stiffness all vanish as r -> r_c from below.
    near = (r < r_c) & (r > 0.99 * r_c)
    assert np.all(np.abs(H[near]) < 1e-2 * 2 * k[near, None, None])


def test_coincident_nodes_in_range_are_an_error():
    x = np.zeros((1, 2, 3))
    assert contact_kernel(x, 1.0, r_c=0.5, order=0)[0][0] == pytest.approx(1.0 / 12)
    with pytest.raises(DegenerateElementError, match="coincident"):
        contact_kernel(x, 1.0, r_c=0.5, order=1)


def test_pairs_exclude_springs_and_triangles_and_match_brute_force():
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(5, 5, seed=2), 0.1)
    rng = np.random.default_rng(3)
    x = rng.uniform(0, 2.5, (lat.n_nodes, 3))
    c = Contact(lat, range=0.6)
    bonded = {tuple(sorted(p)) for p in lat.springs.tolist()}
    bonded |= {tuple(sorted(p)) for t in lat.triangles.tolist()
               for p in itertools.combinations(t, 2)}
    brute = {(i, j) for i, j in itertools.combinations(range(lat.n_nodes), 2)
             if np.linalg.norm(x[i] - x[j]) < 0.6 and (i, j) not in bonded}
    assert brute  # the test means something
    assert {tuple(p) for p in c.pairs(x).tolist()} == brute


def _crushed(seed=0):
    """A 5 x 5 sheet with its nodes squeezed together at random: many contact pairs."""
    lat = springfem.lattices.equilateral(5, 5)
    rng = np.random.default_rng(seed)
    x = lat.points * 0.4 + 0.15 * rng.standard_normal((lat.n_nodes, 3))
    return lat, x


def test_model_with_contact_matches_brute_force_pair_sum_and_fd():
    lat, x = _crushed()
    model = springfem.Model(lat, contact=Contact(lat, range=0.5, stiffness=3.0))
    bare = springfem.Model(lat)
    E, g, H = model.evaluate(x)
    pairs = Contact(lat, range=0.5).pairs(x)
    assert len(pairs) > 5
    r = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    assert E - bare.energy(x) == pytest.approx(pair_energy(r, 0.5, 3.0).sum(), rel=1e-12)
    # Full-model finite differences (the pattern may grow between evaluations).
    h = 1e-6
    Hd = H.toarray()
    for i in np.random.default_rng(4).choice(3 * lat.n_nodes, 12, replace=False):
        dx = np.zeros(3 * lat.n_nodes)
        dx[i] = h
        gp, gm = model.gradient(x.ravel() + dx), model.gradient(x.ravel() - dx)
        fd_e = (model.energy(x.ravel() + dx) - model.energy(x.ravel() - dx)) / (2 * h)
        assert g[i] == pytest.approx(fd_e, rel=1e-6, abs=1e-8)
        np.testing.assert_allclose(Hd[:, i], (gp - gm) / (2 * h), rtol=1e-5, atol=1e-6)


def _stacked(h=1.0):
    """Two unit triangles, the second ``h`` above the first (separate sheets)."""
    tri = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0]])
    points = np.vstack([tri, tri + [0, 0, h]])
    return springfem.lattices.from_mesh(
        __import__("meshio").Mesh(points, [("triangle", np.array([[0, 1, 2], [3, 4, 5]]))]))


@pytest.mark.parametrize(("method", "backend"), [("newton", None), ("flow", None),
                                                 ("newton", "scipy"), ("flow", "krylov")])
def test_contact_equilibrium_closed_form_as_the_pattern_grows(method, backend):
    # The upper triangle (on vertical lines) is pushed down by a wall towards z = 0.3 from
    # z = 1 (out of the contact range 0.9): contacts appear during the relaxation, the
    # pattern grows, the factorisations re-analyse. Equilibrium of each upper node:
    # s (z - 0.3) = k_c (r_c - z)^2 / r_c, solved here in closed form.
    lat = _stacked()
    s, k_c, r_c = 1.0, 10.0, 0.9
    wall = springfem.energy.potentials.wall([3, 4, 5], s, point=(0, 0, 0.3), normal=(0, 0, -1.0))
    model = springfem.Model(lat, terms=[wall], contact=Contact(lat, range=r_c, stiffness=k_c))
    cons = springfem.Constraints(fixed=[0, 1, 2], lines={i: [0, 0, 1.0] for i in (3, 4, 5)})
    res = relax(model, lat.points, method=method, backend=backend, constraints=cons)
    # z - 0.3 = (k_c / r_c) (r_c - z)^2  ->  a z^2 + b z + c = 0
    a = k_c / r_c
    zs = np.roots([a, -2 * a * r_c - 1, a * r_c**2 + 0.3])
    z = zs[(zs > 0.3) & (zs < r_c)].real
    assert res.converged and model.pattern_version >= 1
    np.testing.assert_allclose(res.x[3:, 2], z[0], atol=1e-9)
    np.testing.assert_allclose(res.x[:3], lat.points[:3], atol=0)


def test_reduced_hessian_follows_a_grown_pattern():
    # A problem built before any contact, evaluated where contacts exist: the reduced
    # Hessian must be the free block of the full one (the selection map is rebuilt).
    lat = _stacked(h=2.0)
    model = springfem.Model(lat, contact=Contact(lat, range=0.9))
    cons = springfem.Constraints(fixed=[0, 1])
    prob = springfem.energy.problem.Problem(model, lat.points, cons)
    u = np.zeros(prob.n)
    prob.evaluate(u)
    x = lat.points.copy()
    x[3:, 2] = 0.5
    u = prob.reduce(x - lat.points)
    _, _, H = prob.evaluate(u)
    full = model.hessian(x).toarray()
    free = prob.free_dofs
    assert model.pattern_version == 1
    np.testing.assert_allclose(H.toarray(), full[np.ix_(free, free)], atol=0)


def test_self_intersection_against_a_brute_force_loop():
    lat = springfem.lattices.equilateral(5, 5)
    x = np.random.default_rng(5).uniform(0, 1.5, (lat.n_nodes, 3))  # a tangle
    tri = lat.triangles
    fast = {tuple(p) for p in intersecting_pairs(x, tri).tolist()}
    slow = set()
    for s, t in itertools.combinations(range(len(tri)), 2):
        if set(tri[s]) & set(tri[t]):
            continue
        for P, Q in ((tri[s], tri[t]), (tri[t], tri[s])):
            for i, j in ((0, 1), (1, 2), (2, 0)):
                if _segment_crosses(x[P[i]], x[P[j]], x[Q])[0]:
                    slow.add((s, t))
    assert len(slow) > 3 and fast == slow
    assert self_intersects(x, tri) and not self_intersects(lat.points, tri)


def _segment_crosses(p, q, abc):
    """Independent test: solve p + t (q - p) = a + u (b - a) + v (c - a) by linear algebra."""
    a, b, c = abc
    M = np.column_stack([q - p, a - b, a - c])
    if abs(np.linalg.det(M)) < 1e-14:
        return (False,)
    t, u, v = np.linalg.solve(M, a - p)
    return (0 <= t <= 1 and u >= 0 and v >= 0 and u + v <= 1,)


def test_default_range_keeps_flat_and_shaped_sheets_free_of_contact():
    # The contact must not act on ordinary sheets: non-bonded nodes are >= sqrt 3 a apart
    # when flat, and 2 R sin(sqrt 3 a / 2 R) = 1.56 a apart on a 7 x 7 sheet wrapped on a
    # 3 pi / 2 cylinder (R = 1.1 a).
    lat = springfem.lattices.with_edge_springs(springfem.lattices.puckered(7, 7), 0.1)
    c = Contact(lat, range=CONTACT_RANGE)
    assert len(c.pairs(lat.points)) == 0
    x, _ = goals.wrap_on_cylinder(lat.points[:, :2], 1.5 * np.pi)
    assert len(c.pairs(x)) == 0
    assert len(Contact(lat, range=1.6).pairs(x)) > 0  # and the check can fail
