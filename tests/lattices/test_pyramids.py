"""Lower and higher pyramids, apex rims and apex heights, against closed forms."""

import numpy as np
import pytest

import springfem
from springfem.analysis.geometry import apex_heights, rms_thickness
from springfem.lattices import apex_rims, puckered, puckered_scaled
from springfem.solvers.starts import flat_start


@pytest.mark.parametrize("scale", [0.0, 0.3, 1.0, 2.0])
def test_scaled_excess_is_the_puckered_rule_with_scaled_lengths(scale):
    lat = puckered_scaled(9, 9, scale)
    ref = puckered(9, 9, a_m=1.05, a_l=1.15)
    np.testing.assert_allclose(lat.rest_length - 1.0, scale * (ref.rest_length - 1.0),
                               atol=1e-15)


def test_apex_rims_are_the_six_neighbours_found_by_distance():
    lat = puckered(8, 9)
    centres, rims = apex_rims(lat)
    xy = lat.points[:, :2]
    for c, rim in zip(centres, rims):
        d = np.linalg.norm(xy - xy[c], axis=1)
        assert sorted(rim.tolist()) == np.flatnonzero(np.abs(d - 1.0) < 1e-9).tolist()
        assert (lat.point_data["colour"][rim] != 0).all()


def test_apex_height_of_a_lifted_pyramid_in_any_pose():
    lat = puckered(7, 7)
    centres, rims = apex_rims(lat)
    x = lat.points.copy()
    h = np.linspace(0.1, 0.3, len(centres))
    x[centres, 2] += h
    rng = np.random.default_rng(0)
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    Q *= np.sign(np.linalg.det(Q))
    moved = x @ Q.T + [1.0, -2.0, 0.5]
    np.testing.assert_allclose(apex_heights(moved, centres, rims), h, rtol=1e-12)


def test_relaxed_apex_height_goes_as_the_square_root_of_the_excess():
    heights = {}
    for scale in (0.25, 1.0):
        lat = puckered_scaled(6, 6, scale)
        model = springfem.Model(lat, bending="paper")
        res = springfem.relax(model, flat_start(lat, 1e-3, 0), method="newton")
        assert res.converged
        c, rim = apex_rims(lat)
        heights[scale] = np.abs(apex_heights(res.x, c, rim)).mean()
    # a pyramid of slant a (1 + d) over a rim at distance a stands a sqrt(2 d) high
    assert heights[1.0] / heights[0.25] == pytest.approx(2.0, rel=0.1)


def test_rms_thickness_of_a_tilted_corrugation():
    x0, y0 = np.meshgrid(np.arange(9.0), np.arange(7.0))
    z0 = 0.2 * np.cos(np.pi * x0)        # +-0.2: rms exactly 0.2 over whole periods
    pts = np.column_stack([x0.ravel(), y0.ravel(), z0.ravel()])
    idx = np.arange(63).reshape(7, 9)
    tri = np.concatenate([np.column_stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(),
                                           idx[1:, 1:].ravel()]),
                          np.column_stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(),
                                           idx[1:, :-1].ravel()])])
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    t, ratio = rms_thickness(pts @ R.T, tri)
    # mean of z over the grid is 0.2 / 9 (five +0.2 columns, four -0.2)
    z = z0.ravel() - z0.mean()
    assert t == pytest.approx(np.sqrt(np.mean(z**2)), rel=1e-9)
    assert ratio == pytest.approx(t / np.sqrt(8.0 * 6.0), rel=1e-9)


def test_bad_scale_and_rims_are_named():
    with pytest.raises(ValueError, match="scale"):
        puckered_scaled(5, 5, -0.5)
    with pytest.raises(ValueError, match="rims"):
        apex_heights(np.zeros((4, 3)), np.array([0]), np.array([[1, 2]]))
    with pytest.raises(ValueError, match="apex"):
        apex_rims(springfem.lattices.equilateral(4, 4))
