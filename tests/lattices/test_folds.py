"""Fold lines against brute-force loops over the lattice's edges."""

import math

import numpy as np
import pytest

import springfem
from springfem.lattices import equilateral, fold_lines, pattern_lines, puckered

SQ3 = math.sqrt(3.0)


def _on(p, q, point, direction, ray, tol):
    """Both p and q within tol of the line (or ray), by explicit geometry."""
    ux, uy = direction
    for x, y in (p, q):
        rx, ry = x - point[0], y - point[1]
        if abs(rx * uy - ry * ux) > tol:
            return False
        if ray and rx * ux + ry * uy < -tol:
            return False
    return True


def test_a_fold_along_an_interior_row_takes_its_horizontal_edges():
    rows, cols = 7, 9
    lat = equilateral(rows, cols)
    for j in range(1, rows - 1):
        f = fold_lines(lat, lines=[[[0.0, j * SQ3 / 2], [1.0, 0.0]]])
        assert f.springs.sum() == cols - 1
        assert f.hinges.sum() == cols - 1


@pytest.mark.parametrize("line", [[[0.0, 0.0], [1.0, 0.0]],            # a boundary row
                                  [[0.0, 0.5], [1.0, 0.0]],            # between rows
                                  [[3.0, 3.0], [0.0, 1.0]]])           # not a lattice direction
def test_a_line_along_no_hinge_edge_is_refused(line):
    with pytest.raises(ValueError, match="no hinge edge"):
        fold_lines(equilateral(7, 9), lines=[line])


def test_default_patterns_follow_the_lattice_directions():
    lat = puckered(24, 24)
    radial = fold_lines(lat, "radial")
    cross = fold_lines(lat, "cross")
    parallel = fold_lines(lat, "parallel")
    # six rays of about 11 edges from the central node; three lines of about 22
    assert 50 <= radial.hinges.sum() <= 72
    assert 50 <= cross.hinges.sum() <= 72
    assert parallel.hinges.sum() == 3 * 23


@pytest.mark.parametrize("pattern, count, angle", [
    ("radial", 6, 0.0), ("radial", 3, np.pi / 3), ("cross", 3, 0.0), ("cross", 1, np.pi / 3),
    ("parallel", 3, 0.0), ("parallel", 2, 2 * np.pi / 3)])
def test_patterns_match_a_brute_force_loop(pattern, count, angle):
    lat = puckered(11, 12)
    f = fold_lines(lat, pattern, count, angle=angle)
    lines, rays = pattern_lines(lat.points, pattern, count, angle)
    xy = lat.points[:, :2]
    want_h = [any(_on(xy[b], xy[c], l[0], l[1], r, 0.25) for l, r in zip(lines, rays))
              for _, b, c, _ in lat.hinges()]
    want_s = [any(_on(xy[u], xy[v], l[0], l[1], r, 0.25) for l, r in zip(lines, rays))
              for u, v in lat.springs]
    assert f.hinges.tolist() == want_h
    assert f.springs.tolist() == want_s
    assert f.hinges.sum() > 0


def test_radial_lines_are_equally_spaced_rays_from_the_centre():
    lat = equilateral(9, 9)
    lines, rays = pattern_lines(lat.points, "radial", 4, angle=0.1)
    assert rays.all()
    # the central node: row 4 (even, not shifted), column 4
    np.testing.assert_allclose(lines[:, 0], [[4.0, 4 * SQ3 / 2]] * 4)
    angles = np.arctan2(lines[:, 1, 1], lines[:, 1, 0])
    np.testing.assert_allclose(np.diff(np.unwrap(angles)), np.pi / 2)


def test_weak_hinges_and_springs_reach_the_energy():
    lat = equilateral(7, 7)
    f = fold_lines(lat, lines=[[[0.0, 3 * SQ3 / 2], [1.0, 0.0]]])
    C0 = springfem.energy.terms.default_C(1.0, 1.0)
    x = lat.points.copy()
    x[:, 2] = 0.3 * np.abs(x[:, 1] - 3 * SQ3 / 2)  # a V-fold along the line
    x[:, 1] *= 1.01                                   # and a stretch
    weak = springfem.Model(lat, bending="paper", C=C0 * f.hinge_factor(0.1))
    full = springfem.Model(lat, bending="paper", C=C0)
    # brute force: hinge energies summed one by one with their own constants
    from springfem.elements.hinges import paper_energy
    e_h = paper_energy(x[lat.hinges()], C0)
    bars = springfem.Model(lat).energy(x)
    assert weak.energy(x) == pytest.approx(bars + np.sum(np.where(f.hinges, 0.1, 1.0) * e_h),
                                           rel=1e-12)
    assert full.energy(x) == pytest.approx(bars + e_h.sum(), rel=1e-12)
    soft = f.weaken_springs(lat, 0.2)
    k = np.where(f.springs, 0.2, 1.0)
    L = np.linalg.norm(x[lat.springs[:, 0]] - x[lat.springs[:, 1]], axis=1)
    assert springfem.Model(soft).energy(x) == pytest.approx(
        np.sum(0.5 * k * (L - lat.rest_length) ** 2), rel=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"pattern": "spiral"}, "pattern"), ({"count": 0}, "count"), ({"width": 0}, "width"),
    ({"lines": [[0, 0], [1, 0]]}, "shape"), ({"lines": [[[0, 0], [0, 0]]]}, "direction"),
])
def test_bad_fold_lines_are_named(kw, match):
    with pytest.raises(ValueError, match=match):
        fold_lines(equilateral(4, 4), **kw)


def test_bad_weakening_is_named():
    f = fold_lines(equilateral(5, 5), "cross")
    for w in (0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="weakening"):
            f.hinge_factor(w)
