"""L-BFGS preconditioned by a lagged factor: Newton's minimum, Hessians only at refreshes."""

import numpy as np
import pytest
import scipy.sparse as sp

import springfem
from springfem.solvers import linalg
from springfem.solvers.plbfgs import plbfgs

DIRECT = "cholmod" if linalg.have_cholmod() else "scipy"


# -- plbfgs ------------------------------------------------------------------------------


def test_plbfgs_reaches_newtons_minimum(sheet):
    from springfem.analysis.geometry import kabsch

    _, model, x0 = sheet
    ref = springfem.relax(model, x0, gtol=1e-11, subproblem="exact")
    start = ref.x + 1e-2 * np.random.default_rng(0).standard_normal(ref.x.shape)
    newton = springfem.relax(model, start, gtol=1e-10)
    pl = springfem.relax(model, start, method="plbfgs", gtol=1e-10)
    assert pl.converged and newton.converged and pl.method == "plbfgs"
    assert kabsch(pl.x, newton.x)[2] < 1e-6
    assert pl.energy == pytest.approx(newton.energy, rel=1e-9)
    # Hessians only at the refreshes of the preconditioner, every 15 iterations by default
    assert pl.nhess <= pl.nit // 15 + 2 and pl.nfactor >= pl.nhess


def test_plbfgs_options_reach_the_run(sheet):
    _, model, x0 = sheet
    res = springfem.relax(model, x0, method="plbfgs", gtol=1e-9, refactor_every=5,
                          maxiter=40)
    assert res.nhess == -(-res.nit // 5)  # one refresh per started block of 5 iterations
    with pytest.raises(TypeError):
        springfem.relax(model, x0, method="plbfgs", subproblem="exact")


class Quadratic:
    """E = 1/2 u.A.u - b.u with a random SPD A: the minimum is A^-1 b in closed form."""

    def __init__(self, n=40, seed=0):
        rng = np.random.default_rng(seed)
        Q = rng.standard_normal((n, n))
        self.A = sp.csr_matrix(Q @ Q.T / n + np.diag(rng.uniform(0.1, 2.0, n)))
        self.b = rng.standard_normal(n)
        self.n, self.scale = n, 1.0

    def evaluate(self, u, order):
        g = self.A @ u - self.b
        return 0.5 * u @ (self.A @ u) - self.b @ u, g, self.A if order >= 2 else None

    def full(self, u):
        return np.zeros((0, 3))


def test_plbfgs_reaches_the_closed_form_minimum_of_a_quadratic():
    q = Quadratic()
    res = plbfgs(q, np.zeros(q.n), linalg.make_factor("scipy"), gtol_abs=1e-12)
    exact = np.linalg.solve(q.A.toarray(), q.b)
    assert res.converged and np.max(np.abs(res.u - exact)) < 1e-10
    # Hessians only at the preconditioner's refreshes, every 15 iterations by default
    assert res.nhess == -(-res.nit // 15)
