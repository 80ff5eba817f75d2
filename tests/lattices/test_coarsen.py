"""Coarsening: the kept nodes, the coarse metric and the prolongation, each against a
construction of its own (a greedy loop, closed-form lengths, affine maps, Euler's formula)."""

import numpy as np
import pytest

from springfem.lattices import equilateral, random
from springfem.lattices.coarsen import coarsen, independent_nodes, mean_plane
from springfem.lattices.lattice import Lattice


def _with_rest(lat, rest):
    return Lattice(lat.points, lat.triangles, lat.springs, rest, lat.stiffness, a=lat.a)


def _lengths(lat):
    x = lat.points
    return np.linalg.norm(x[lat.springs[:, 1]] - x[lat.springs[:, 0]], axis=1)


def _cap(n=13, radius=12.0):
    """An equilateral patch lifted onto a sphere (a cap), its rest lengths its 3-D ones."""
    lat = equilateral(n, n)
    x = lat.points - lat.points.mean(axis=0)
    z = np.sqrt(radius ** 2 - x[:, 0] ** 2 - x[:, 1] ** 2) - radius
    pts = np.c_[x[:, :2], z]
    flat = Lattice(pts, lat.triangles, lat.springs, 1.0, 1.0, a=lat.a)
    return _with_rest(flat, _lengths(flat))


def test_independent_nodes_is_the_greedy_maximal_independent_set():
    lat = random(9, 11, seed=3)
    prio = np.random.default_rng(1).permutation(lat.n_nodes).astype(float)
    kept = independent_nodes(lat.n_nodes, lat.springs, prio)
    neighbours = [set() for _ in range(lat.n_nodes)]
    for i, j in lat.springs:
        neighbours[i].add(j)
        neighbours[j].add(i)
    greedy = set()
    for i in np.argsort(-prio):  # the sequential greedy algorithm, node by node
        if not neighbours[i] & greedy:
            greedy.add(int(i))
    assert set(kept.tolist()) == greedy
    assert all(not (neighbours[i] & greedy) for i in greedy)  # independent
    assert all(i in greedy or neighbours[i] & greedy for i in range(lat.n_nodes))  # maximal


def test_an_unstrained_sheet_stays_unstrained_flat_or_curved():
    for lat in (equilateral(12, 12), _cap()):
        c = coarsen(lat)
        np.testing.assert_allclose(c.lattice.rest_length, _lengths(c.lattice), rtol=1e-12)


def test_a_constant_anisotropic_metric_gives_its_closed_form_lengths():
    lat = equilateral(12, 14)
    d = lat.points[lat.springs[:, 1]] - lat.points[lat.springs[:, 0]]
    stretch = np.array([1.3, 0.9])
    c = coarsen(_with_rest(lat, np.linalg.norm(d[:, :2] * stretch, axis=1)))
    dc = c.lattice.points[c.lattice.springs[:, 1]] - c.lattice.points[c.lattice.springs[:, 0]]
    np.testing.assert_allclose(c.lattice.rest_length, np.linalg.norm(dc[:, :2] * stretch, axis=1),
                               rtol=1e-10)


def test_a_growing_metric_matches_the_integral_along_each_new_edge():
    lat = equilateral(17, 17)
    x = lat.points - lat.points.mean(axis=0)
    R = 0.5 * np.ptp(x[:, 0])

    def s(p):  # isotropic stretch factor 1 + 0.15 (r / R)^2
        return 1 + 0.15 * np.sum(p[..., :2] ** 2, axis=-1) / R ** 2

    def integral(a, b, m=400):  # closed-form path length by a fine midpoint rule
        t = (np.arange(m) + 0.5) / m
        pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
        return np.linalg.norm(b - a, axis=1) * s(pts).mean(axis=1)

    e = lat.springs
    c = coarsen(_with_rest(lat, integral(x[e[:, 0]], x[e[:, 1]])))
    xc = c.lattice.points - lat.points.mean(axis=0)
    ce = c.lattice.springs
    rel = np.abs(c.lattice.rest_length / integral(xc[ce[:, 0]], xc[ce[:, 1]]) - 1)
    rim = c.lattice.boundary_nodes()
    interior = ~(rim[ce[:, 0]] & rim[ce[:, 1]])
    assert np.max(rel[interior]) < 2e-3, np.max(rel[interior])
    # rim edges that cut across the zigzag of the fine rim run partly outside the sheet
    assert np.max(rel) < 3e-2


def test_prolongation_injects_and_reproduces_affine_maps():
    for lat in (random(11, 12, seed=2), _cap()):
        c = coarsen(lat)
        P = c.prolongation
        np.testing.assert_allclose(P.sum(axis=1).A1, 1.0, atol=1e-12)
        np.testing.assert_allclose(P[c.nodes].toarray(), np.eye(len(c.nodes)), atol=1e-12)
        rng = np.random.default_rng(0)
        A, b = rng.standard_normal((3, 3)), rng.standard_normal(3)
        Y = mean_plane(lat.points)
        fine = np.c_[Y, np.zeros(len(Y))] @ A.T + b  # affine in the plane coordinates
        np.testing.assert_allclose(P @ fine[c.nodes], fine, atol=1e-10)


def test_the_coarse_sheet_is_a_disc_oriented_as_the_fine_one():
    lat = equilateral(15, 13)
    c = coarsen(lat).lattice
    n_edges = len(np.unique(np.sort(c.springs, axis=1), axis=0))
    assert c.n_nodes - n_edges + c.n_triangles == 1  # Euler characteristic of a disc
    assert lat.n_nodes / 5 < c.n_nodes < lat.n_nodes / 2

    def normals(la):
        p = la.points[la.triangles]
        return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 2]

    assert np.all(np.sign(normals(c)) == np.sign(normals(lat)[0]))


def test_a_sheet_folded_over_its_plane_is_refused():
    lat = equilateral(8, 8)
    x = lat.points.copy()
    half = x[:, 0] > np.median(x[:, 0])
    x[half, 0] = 2 * np.median(x[:, 0]) - x[half, 0]  # fold the right half back over the left
    x[half, 2] = 1.0
    folded = Lattice(x, lat.triangles, lat.springs, lat.rest_length, 1.0, a=lat.a,
                     validate=False)
    with pytest.raises(ValueError, match="folds over its mean plane"):
        coarsen(folded)


def test_straight_rims_give_no_slivers_at_any_level():
    import warnings

    lat = random(100, 100, seed=0)  # straight rims of collinear nodes
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no re-oriented triangles, no bad rest lengths
        for _ in range(3):
            lat = coarsen(lat).lattice
            p = lat.points[lat.triangles]
            e = [p[:, 1] - p[:, 0], p[:, 2] - p[:, 1], p[:, 0] - p[:, 2]]
            area = 0.5 * np.linalg.norm(np.cross(e[0], -e[2]), axis=1)
            quality = 4 * np.sqrt(3) * area / sum(np.sum(v ** 2, axis=1) for v in e)
            assert quality.min() > 0.1
