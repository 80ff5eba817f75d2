"""Hierarchical frustration against constructions that do not use its metric or its cells."""

import numpy as np
import pytest

from springfem.lattices import hierarchical, superlattice_factor
from springfem.lattices.superlattices import PUCKERED_EXCESS, RANDOM_SPREAD, triangle_metric

SQ3 = np.sqrt(3.0)


def _index(lat):
    """Node index of axial (p, r) = (col - row // 2, row), and the rest length of a pair."""
    i, j = lat.point_data["col"], lat.point_data["row"]
    node = {(int(p), int(r)): n for n, (p, r) in enumerate(zip(i - j // 2, j))}
    rest = {tuple(sorted(map(int, s))): float(l) for s, l in zip(lat.springs, lat.rest_length)}
    return node, rest


def _coarse_puckered_rest(P, R, Q, S):
    """The puckered rule on the coarse lattice, read off the colours (p - r) mod 3 directly."""
    c1, c2 = (P - R) % 3, (Q - S) % 3
    if 0 not in (c1, c2):
        return 1.0
    rim = c2 if c1 == 0 else c1
    return 1.0 + (PUCKERED_EXCESS[0] if rim == 1 else PUCKERED_EXCESS[1])


@pytest.mark.parametrize("b", [2, 3, 4])
def test_fine_springs_along_a_coarse_edge_add_up_to_its_rest_length(b):
    # Walk each coarse edge fine node by fine node (lattice offsets), sum the rest lengths.
    lat = hierarchical(13, 14, levels=1, ratio=b, base="equilateral")
    node, rest = _index(lat)
    checked = 0
    for (p, r) in list(node):
        if p % b or r % b:
            continue
        for dp, dr in [(1, 0), (0, 1), (-1, 1)]:
            path = [node.get((p + t * dp, r + t * dr)) for t in range(b + 1)]
            if None in path:
                continue
            total = sum(rest[tuple(sorted(e))] for e in zip(path, path[1:]))
            want = b * _coarse_puckered_rest(p // b, r // b, p // b + dp, r // b + dr)
            assert total == pytest.approx(want, rel=1e-12)
            checked += 1
    assert checked > 20


def test_a_spring_parallel_to_a_coarse_edge_takes_that_edges_stretch():
    # Every fine spring is parallel to one of the three edges of its coarse triangle, so
    # with one puckered level on an equilateral base only the three stretches occur.
    lat = hierarchical(20, 20, levels=1, ratio=3, base="equilateral")
    values = np.unique(lat.rest_length.round(10))
    assert values.tolist() == [1.0, 1.0 + PUCKERED_EXCESS[0], 1.0 + PUCKERED_EXCESS[1]]


def test_metric_of_an_affine_map_is_recovered():
    rng = np.random.default_rng(3)
    F = rng.normal(size=(50, 2, 2)) + 2 * np.eye(2)
    base = rng.normal(size=(50, 3, 2))
    edges = base[:, [1, 2, 0]] - base
    lengths = np.linalg.norm(np.einsum("tij,tkj->tki", F, edges), axis=2)
    G = triangle_metric(edges, lengths)
    np.testing.assert_allclose(G, np.einsum("tki,tkj->tij", F, F), rtol=1e-10, atol=1e-12)


def test_collinear_triangle_has_no_metric():
    with pytest.raises(ValueError, match="degenerate"):
        triangle_metric([[[1, 0], [1, 0], [-2, 0]]], [[1, 1, 2]])


def test_random_levels_are_one_excess_per_coarse_cell():
    lat = hierarchical(16, 16, levels=1, ratio=4, base="equilateral", pattern="random",
                       amplitudes=[2.0], seed=5)
    f = lat.rest_length  # base rest lengths are 1
    assert np.all(np.abs(f - 1.0) <= 0.5 * 2.0 * RANDOM_SPREAD + 1e-12)
    # springs with both ends strictly inside one coarse cell share its factor: cells found
    # here by brute force from barycentric coordinates of the coarse triangles.
    xy = lat.points[:, :2]
    lam = 4.0
    groups = {}
    for s, (u, v) in enumerate(lat.springs):
        R0 = int(xy[u, 1] / (lam * SQ3 / 2))
        P0 = int(np.floor(xy[u, 0] / lam - R0 / 2))
        for P in range(P0 - 2, P0 + 2):
            for R in range(R0 - 1, R0 + 2):
                for tri in ([(P, R), (P + 1, R), (P, R + 1)],
                            [(P + 1, R), (P + 1, R + 1), (P, R + 1)]):
                    c = np.array([[lam * (p + r / 2), lam * r * SQ3 / 2] for p, r in tri])
                    T = np.column_stack([c[1] - c[0], c[2] - c[0]])
                    inside = True
                    for w in (xy[u], xy[v]):
                        a, b = np.linalg.solve(T, w - c[0])
                        inside &= a > 1e-9 and b > 1e-9 and a + b < 1 - 1e-9
                    if inside:
                        groups.setdefault((P, R, tri[0][0] - P), []).append(f[s])
    assert len(groups) > 5
    for values in groups.values():
        assert np.ptp(values) < 1e-12
    assert len({round(v[0], 12) for v in groups.values()}) > 3


def test_levels_multiply_and_seed_is_deterministic():
    one = hierarchical(12, 12, levels=1, ratio=2, base="random", pattern="random", seed=1)
    two = hierarchical(12, 12, levels=2, ratio=2, base="random", pattern="random", seed=1)
    f2 = superlattice_factor(two.points, two.springs, 4.0, "random", 1.0, seed=3)
    np.testing.assert_allclose(two.rest_length, one.rest_length * f2, rtol=1e-14)
    again = hierarchical(12, 12, levels=2, ratio=2, base="random", pattern="random", seed=1)
    np.testing.assert_array_equal(two.rest_length, again.rest_length)
    other = hierarchical(12, 12, levels=2, ratio=2, base="random", pattern="random", seed=2)
    assert not np.allclose(two.rest_length, other.rest_length)


def test_zero_levels_is_the_base_builder():
    from springfem.lattices import puckered
    np.testing.assert_array_equal(hierarchical(9, 9, levels=0).rest_length,
                                  puckered(9, 9).rest_length)


@pytest.mark.parametrize("kw, match", [
    ({"levels": -1}, "levels"), ({"ratio": 1.0}, "ratio"), ({"amplitudes": [1.0]}, "amplitudes"),
    ({"amplitudes": [1.0, -1.0]}, "amplitudes"), ({"base": "hex"}, "base"),
    ({"pattern": "stripes"}, "pattern"),
])
def test_bad_parameters_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        hierarchical(6, 6, **kw)


def test_relaxed_relief_grows_with_the_levels_wavelength():
    # Same relative excess at both wavelengths: the relaxed sheet's rms thickness should go
    # as lambda (about 2x for ratio 6 against 3), where the sheet spans several coarse cells.
    import springfem
    from springfem.analysis.geometry import rms_thickness
    from springfem.solvers.starts import flat_start

    t = {}
    for b in (3, 6):
        lat = hierarchical(30, 30, levels=1, ratio=b, base="equilateral")
        res = springfem.relax(springfem.Model(lat, bending="paper"), flat_start(lat, 1e-3, 0),
                              method="newton")
        assert res.converged
        t[b] = rms_thickness(res.x, lat.triangles)[0]
    assert 1.5 < t[6] / t[3] < 2.5
