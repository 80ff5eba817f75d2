"""External potentials and loads: finite-difference checks and their physics."""

import numpy as np
import pytest

import springfem
from springfem.energy import potentials


def _fd_check(term, x, h=1e-6):
    """Central differences of the per-node kernel's energy and gradient."""
    args = term.args
    e, g, H = term.kernel(x, *args, order=2, **term.kwargs)
    n = len(x)
    for c in range(3):
        dx = np.zeros_like(x)
        dx[:, 0, c] = h
        ep, gp, _ = term.kernel(x + dx, *args, order=2, **term.kwargs)
        em, gm, _ = term.kernel(x - dx, *args, order=2, **term.kwargs)
        np.testing.assert_allclose(g[:, c], (ep - em) / (2 * h), rtol=1e-6, atol=1e-8)
        if H is not None:
            np.testing.assert_allclose(H[:, :, c], (gp - gm) / (2 * h), rtol=1e-6, atol=1e-8)
    assert e.shape == (n,)


@pytest.mark.parametrize("radius", [0.0, 1.5])
def test_radial_potential_derivatives(radius):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((20, 1, 3)) * 2 + np.array([0.0, 0.5, 0.5])
    term = potentials.radial(np.arange(20), 0.7, point=(1.0, 0.0, 0.0), axis=(1.0, 1.0, 0.0),
                             radius=radius)
    _fd_check(term, x)
    e = term.kernel(x, *term.args, order=0, **term.kwargs)[0]
    d = x[:, 0] - [1.0, 0.0, 0.0]
    a = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    r = np.linalg.norm(d - (d @ a)[:, None] * a, axis=1)
    np.testing.assert_allclose(e, 0.35 * (r - radius) ** 2)


def test_wall_derivatives_and_one_sidedness():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((30, 1, 3))
    x = x[np.abs(x[:, 0, 2]) > 1e-3]  # away from the kink of the penalty
    term = potentials.wall(np.arange(len(x)), 2.0, point=(0, 0, 0), normal=(0, 0, 1))
    _fd_check(term, x)
    e = term.kernel(x, *term.args, order=0, **term.kwargs)[0]
    assert np.all(e[x[:, 0, 2] > 0] == 0) and np.all(e[x[:, 0, 2] < 0] > 0)


def test_point_force_obeys_hooke():
    # Node 1 of a 2 x 2 patch is held by bars to 0 (along x), 2 and 3 (at +-60 degrees): its
    # linear stiffness along x is 1 + 2 cos^2(60) = 1.5, so a force f moves it by f / 1.5.
    lat = springfem.lattices.equilateral(2, 2)
    f = 1e-4
    model = springfem.Model(lat, terms=[potentials.point_forces([1], [f, 0.0, 0.0])])
    res = springfem.relax(model, constraints=springfem.Constraints(fixed=[0, 2, 3]))
    assert res.converged
    assert res.x[1, 0] - 1.0 == pytest.approx(f / 1.5, rel=1e-3)
    assert abs(res.x[1, 1]) < 1e-3 * f
    assert res.energy - model.energy(lat.points) == pytest.approx(-0.5 * f**2 / 1.5, rel=1e-3)


def test_radial_squeeze_shrinks_a_cylinder():
    lat = springfem.lattices.equilateral(6, 6)
    from springfem.protocols.goals import wrap_on_cylinder

    x0, R = wrap_on_cylinder(lat.points, 1.5 * np.pi)
    centre = (0.0, 0.0, 0.0)
    squeeze = potentials.radial(np.arange(lat.n_nodes), 0.05, point=centre)
    model = springfem.Model(lat, bending="paper", terms=[squeeze])
    res = springfem.relax(model, x0, maxiter=300)
    r0 = np.linalg.norm(x0[:, 1:], axis=1).mean()
    r1 = np.linalg.norm(res.x[:, 1:] - res.x[:, 1:].mean(axis=0) * [1, 0], axis=1).mean()
    assert res.grad_norm < 1e-6
    assert r1 < r0


def test_bad_potential_parameters():
    with pytest.raises(ValueError, match="strength"):
        potentials.radial([0], -1.0)
    with pytest.raises(ValueError, match="axis"):
        potentials.radial([0], 1.0, axis=(0, 0, 0))
    with pytest.raises(ValueError, match="normal"):
        potentials.wall([0], 1.0, normal=(0, 0, 0))
    with pytest.raises(ValueError, match="finite"):
        potentials.point_forces([0], [np.nan, 0, 0])
