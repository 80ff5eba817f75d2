"""Pseudo-arc-length continuation: the von Mises truss snap-through in closed form."""

import numpy as np
import pytest

import springfem
from springfem.lattices import Lattice
from springfem.protocols.continuation import continuation

L, h, k = 1.0, 0.5, 1.0


def _truss():
    """Two bars from supports at (-L, 0, 0) and (L, 0, 0) to an apex at (0, 0, h)."""
    points = np.array([[-L, 0.0, 0.0], [L, 0.0, 0.0], [0.0, 0.0, h]])
    springs = np.array([[0, 2], [1, 2]])
    l0 = np.hypot(L, h)
    lat = Lattice(points, np.array([[0, 1, 2]]), springs, np.full(2, l0), np.full(2, k))
    c = springfem.Constraints(fixed=[0, 1], lines={2: [0.0, 0.0, 1.0]})
    return lat, c, l0


def _closed_form(z, l0):
    """Downward load that holds the apex at height z: P = 2 k z (l0 / l - 1)."""
    return 2 * k * z * (l0 / np.hypot(L, z) - 1)


def test_von_mises_truss_path_and_limit_load():
    lat, c, l0 = _truss()
    model = springfem.Model(lat)
    out = continuation(model, lat.points, [2], [0.0, 0.0, -1.0], constraints=c, ds=0.02,
                       steps=400, max_displacement=2 * h + 0.05)
    assert out["converged"]
    z = out["x"][:, 2, 2]
    assert z[-1] < -h  # snapped through to the inverted side, past the limit points
    np.testing.assert_allclose(out["load"], _closed_form(z, l0), atol=1e-9)
    l_star = (l0 * L**2) ** (1 / 3)
    z_star = np.sqrt(l_star**2 - L**2)
    p_max = 2 * k * z_star * (l0 / l_star - 1)
    limits = out["limit_loads"]
    assert len(limits) == 2  # the maximum (snap-through) and the minimum on the way back
    assert limits.max() == pytest.approx(p_max, rel=2e-4)
    assert limits.min() == pytest.approx(-p_max, rel=2e-4)
    # The stiffness along the path vanishes at the limit points and is negative between.
    lo = out["lowest_eigenvalue"]
    i, j = out["limit_points"]
    assert np.all(lo[i + 1:j - 1] < 0) and lo[0] > 0 and lo[-1] > 0


def test_rejects_a_start_that_is_not_an_equilibrium():
    lat, c, _ = _truss()
    x = lat.points.copy()
    x[2, 2] += 0.1
    with pytest.raises(ValueError, match="not an equilibrium"):
        continuation(springfem.Model(lat), x, [2], [0, 0, -1], constraints=c)
