"""Springback of a shaped, nearly closed puckered cylinder."""

import numpy as np
import pytest

import springfem
from springfem.protocols.shape import shape
from springfem.protocols.springback import fit_axis, springback


@pytest.fixture(scope="module")
def shaped():
    return shape(springfem.lattices.puckered(7, 7), angle=1.9 * np.pi, edge_springs=0.1)


def test_fit_axis_recovers_a_cylinder():
    lat = springfem.lattices.equilateral(5, 6)
    x, R = springfem.geometry.wrap_on_cylinder(lat.points, 1.5 * np.pi)
    x = x + np.array([0.0, 0.3, -0.7])
    point, radius = fit_axis(x)
    np.testing.assert_allclose(point[1:], [0.3, -0.7], atol=1e-12)
    assert radius == pytest.approx(R, rel=1e-12)


def test_weak_squeezes_return_and_a_strong_one_does_not(shaped):
    out = springback(shaped["model"], shaped["x"], strengths=[1e-5, 1e-3, 0.3])
    weak, mid, strong = out["steps"]
    assert all(s["converged"] for s in out["steps"])
    assert 0 < weak["deformation"] < mid["deformation"] < strong["deformation"]
    assert weak["returned"] and weak["residual_strain"] < 1e-8
    assert not strong["returned"] and strong["residual_strain"] > 1e-3
    returned = [s["deformation"] for s in out["steps"] if s["returned"]]
    assert out["max_recovered"] == pytest.approx(max(returned))
    # The irreversible change is localised: far fewer hinges carry it than there are.
    n_hinges = len(shaped["lattice"].hinges())
    assert 1 <= out["ipr"] < n_hinges / 2
    assert len(out["moved_most"]) == 5


def test_bad_strengths_are_rejected(shaped):
    with pytest.raises(ValueError, match="increasing"):
        springback(shaped["model"], shaped["x"], strengths=[1e-2, 1e-3])
