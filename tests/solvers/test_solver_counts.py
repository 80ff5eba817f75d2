"""scipy's names on every result: ``fun``, ``jac`` and the evaluation counts ``nfev``,
``njev``, ``nhev``, checked against what the problem's ``evaluate`` was asked for."""

import numpy as np
import pytest

import springfem
from springfem import Constraints, lattices
from springfem.energy.problem import Problem
from springfem.solvers.starts import flat_start

METHODS = ("newton", "flow", "lbfgs", "fire", "plbfgs")


@pytest.fixture(scope="module")
def small():
    lat = lattices.random(4, 4, spread=0.1, seed=1)
    return springfem.Model(lat, bending="paper"), flat_start(lat, 1e-3, seed=0)


@pytest.fixture
def orders(monkeypatch):
    """The ``order`` of every evaluation of a Problem, in call order."""
    seen = []
    original = Problem.evaluate

    def recording(self, u, order=2):
        seen.append(order)
        return original(self, u, order)

    monkeypatch.setattr(Problem, "evaluate", recording)
    return seen


@pytest.mark.parametrize("method", METHODS)
def test_counts_are_the_evaluations_made(small, orders, method):
    model, x0 = small
    res = springfem.relax(model, x0, method=method, gtol=1e-8, backend=None if method in
                          ("lbfgs", "fire") else "scipy")
    assert res.converged
    assert res.nfev == len(orders) > 0
    assert res.njev == sum(o >= 1 for o in orders)
    assert res.nhev == sum(o >= 2 for o in orders)
    if method in ("newton", "flow", "plbfgs"):
        assert res.nhev > 0
    if method == "plbfgs":
        assert res.nhev == res.nhess


@pytest.mark.parametrize("method", METHODS)
def test_fun_and_jac_are_the_energy_and_gradient_at_x(small, method):
    model, x0 = small
    held = [0, 5]
    res = springfem.relax(model, x0, method=method, constraints=Constraints(fixed=held),
                          gtol=1e-8, backend=None if method in ("lbfgs", "fire") else "scipy")
    assert res.fun == res.energy == pytest.approx(model.energy(res.x), rel=1e-12)
    g = model.gradient(res.x).reshape(-1, 3)  # an evaluation of the model of its own
    assert res.jac.shape == res.x.shape == g.shape
    np.testing.assert_allclose(res.jac, g, rtol=0, atol=1e-12 * np.max(np.abs(g)))
    free = np.ones(len(g), dtype=bool)
    free[held] = False
    assert np.max(np.abs(res.jac[free])) == pytest.approx(res.grad_norm, rel=1e-12)
    assert np.max(np.abs(res.jac[held])) > 10 * res.grad_norm  # the held nodes' reactions


def test_the_counts_grow_in_the_callbacks_results(small):
    model, x0 = small
    seen = []
    res = springfem.relax(model, x0, callback=lambda r: seen.append(
        (r.nfev, r.njev, r.nhev, r.fun, "jac" in r)))
    assert [s[:3] for s in seen] == sorted(s[:3] for s in seen)
    assert seen[-1][:3] <= (res.nfev, res.njev, res.nhev)
    assert [s[3] for s in seen] == list(res.history["energy"][1:])
    assert not any(s[4] for s in seen)  # the gradient is given with the final result only


class Quadratic:
    """E = 1/2 u.A u - b.u on two unknowns: gradient A u - b, minimum at A^-1 b."""

    n, scale, force_unit = 2, 1.0, 1.0
    A = np.array([[3.0, 1.0], [1.0, 2.0]])
    b = np.array([1.0, -1.0])

    def evaluate(self, u, order=2):
        import scipy.sparse as sp

        g = self.A @ u - self.b
        return (0.5 * u @ self.A @ u - self.b @ u, g if order >= 1 else None,
                sp.csr_matrix(self.A) if order >= 2 else None)

    def full(self, u):
        return np.array([[u[0], u[1], 0.0]])


@pytest.mark.parametrize("method", ["newton", "lbfgs"])
def test_a_prebuilt_problem_gives_the_gradient_over_its_unknowns(method):
    res = springfem.relax(Quadratic(), method=method, backend=None if method == "lbfgs"
                          else "scipy", gtol=1e-12)
    u = np.linalg.solve(Quadratic.A, Quadratic.b)
    np.testing.assert_allclose(res.u, u, atol=1e-10)
    assert res.jac.shape == (2,)
    np.testing.assert_allclose(res.jac, Quadratic.A @ res.u - Quadratic.b, atol=1e-15)
    assert res.nfev >= res.njev >= 1
