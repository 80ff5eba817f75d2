"""Tests for the baseline minimisers (L-BFGS-B and FIRE) on small closed-form problems."""

import numpy as np
import pytest
import scipy.sparse as sp

from springfem.solvers.baselines import fire, lbfgs
from springfem.solvers.result import History, RelaxResult

METHODS = {"lbfgs": lbfgs, "fire": fire}


class SpringNetwork:
    """Planar spring network, E = 1/2 sum_e (|x_i - x_j| - l_e)^2, in reduced coordinates.

    The unknowns are the free entries of the (N, 2) positions; ``fixed`` (N, 2) is a boolean
    mask of pinned coordinates.
    """

    def __init__(self, X, edges, rest, fixed):
        self.X, self.edges, self.rest = np.asarray(X, float), np.asarray(edges), rest
        self.free = ~np.asarray(fixed).ravel()
        self.n = int(self.free.sum())

    def positions(self, u):
        P = self.X.ravel().copy()
        P[self.free] = u
        return P.reshape(-1, 2)

    def evaluate(self, u, order):
        P = self.positions(u)
        i, j = self.edges.T
        d = P[i] - P[j]
        r = np.linalg.norm(d, axis=1)
        s = r - self.rest
        E = 0.5 * float(s @ s)
        if order == 0:
            return E, None, None
        f = (s / r)[:, None] * d
        G = np.zeros_like(P)
        np.add.at(G, i, f)
        np.add.at(G, j, -f)
        g = G.ravel()[self.free]
        if order == 1:
            return E, g, None
        nn = d / r[:, None]
        nnT = nn[:, :, None] * nn[:, None, :]
        K = nnT + (s / r)[:, None, None] * (np.eye(2) - nnT)
        Ke = np.block([[K, -K], [-K, K]])  # (m, 4, 4) over dofs (2i, 2i+1, 2j, 2j+1)
        dofs = np.stack([2 * i, 2 * i + 1, 2 * j, 2 * j + 1], axis=1)
        rows = np.broadcast_to(dofs[:, :, None], Ke.shape).ravel()
        cols = np.broadcast_to(dofs[:, None, :], Ke.shape).ravel()
        H = sp.csr_array((Ke.ravel(), (rows, cols)), shape=(P.size, P.size))
        return E, g, H[self.free][:, self.free]

    def full(self, u):
        P = self.positions(u)
        return np.column_stack([P, np.zeros(len(P))])


class Rosenbrock:
    """E = (1 - x)^2 + 100 (y - x^2)^2, one node at (x, y, 0); minimum at (1, 1)."""

    n = 2

    def evaluate(self, u, order):
        x, y = u
        E = (1 - x) ** 2 + 100 * (y - x * x) ** 2
        g = np.array([-2 * (1 - x) - 400 * x * (y - x * x), 200 * (y - x * x)])
        H = sp.csr_array([[2 - 400 * (y - x * x) + 800 * x * x, -400 * x], [-400 * x, 200.0]])
        return E, (g if order >= 1 else None), (H if order >= 2 else None)

    def full(self, u):
        return np.array([[u[0], u[1], 0.0]])


class NoHessian:
    """Wrap a problem so that it never gives a Hessian."""

    def __init__(self, problem):
        self.problem, self.n = problem, problem.n

    def evaluate(self, u, order):
        return self.problem.evaluate(u, min(order, 1))

    def full(self, u):
        return self.problem.full(u)


class NanAfter:
    """Wrap a problem so that every evaluation after the first ``k`` returns NaN energy."""

    def __init__(self, problem, k):
        self.problem, self.k, self.calls, self.n = problem, k, 0, problem.n

    def evaluate(self, u, order):
        self.calls += 1
        E, g, H = self.problem.evaluate(u, order)
        return (np.nan if self.calls > self.k else E), g, H

    def full(self, u):
        return self.problem.full(u)


def triangle_patch(nx=4, ny=3, frustrated=False, seed=0):
    """Triangular-lattice patch of unit springs and a perturbed start; returns (problem, u0, Y).

    The two bottom corners are pinned, which removes the planar rigid motions; pinning a
    single node and one coordinate of its neighbour would too, but leaves a soft bending mode
    (lowest eigenvalue ~0.007 against ~0.07 here). Unfrustrated, the rest lengths
    are the edge lengths of a random configuration ``Y`` (N, 2) that honours these
    constraints, so ``Y`` is the minimum, with E = 0; frustrated, they are 1 +- 5 % at
    random, the minimum has E > 0 and ``Y`` is None.
    """
    rng = np.random.default_rng(seed)
    ii, jj = np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij")
    X = np.column_stack([ii.ravel() + 0.5 * jj.ravel(), np.sqrt(3) / 2 * jj.ravel()])
    idx = {(a, b): a * ny + b for a in range(nx) for b in range(ny)}
    edges = [
        (idx[a, b], idx[a + da, b + db])
        for (a, b) in idx
        for da, db in ((1, 0), (0, 1), (-1, 1))
        if (a + da, b + db) in idx
    ]
    edges = np.array(edges)
    fixed = np.zeros_like(X, dtype=bool)
    fixed[[idx[0, 0], idx[nx - 1, 0]]] = True
    if frustrated:
        Y, rest = None, 1.0 + 0.05 * rng.uniform(-1, 1, len(edges))
    else:
        Y = np.where(fixed, X, X + 0.1 * rng.standard_normal(X.shape))
        rest = np.linalg.norm(Y[edges[:, 0]] - Y[edges[:, 1]], axis=1)
    problem = SpringNetwork(X, edges, rest, fixed)
    u0 = X.ravel()[problem.free] + 0.05 * rng.standard_normal(problem.n)
    return problem, u0, Y


@pytest.fixture
def patch():
    return triangle_patch(frustrated=True)[:2]


def test_spring_problem_derivatives(patch):
    # Guard for the test problem itself: central differences of E and g.
    problem, u0 = patch
    _, g, H = problem.evaluate(u0, 2)
    h, eye = 1e-6, np.eye(problem.n)
    g_fd = [
        (problem.evaluate(u0 + h * e, 0)[0] - problem.evaluate(u0 - h * e, 0)[0]) / (2 * h)
        for e in eye
    ]
    H_fd = [
        (problem.evaluate(u0 + h * e, 1)[1] - problem.evaluate(u0 - h * e, 1)[1]) / (2 * h)
        for e in eye
    ]
    np.testing.assert_allclose(g, g_fd, atol=1e-8)
    np.testing.assert_allclose(H.toarray(), np.array(H_fd).T, atol=1e-7)


def check_converged(problem, res, gtol, method):
    assert res.converged and res.status == 0, res.message
    assert res.message == RelaxResult.STATUS_MESSAGES[0]
    assert res.method == method and res.backend == "none" and res.nfactor == 0
    # The reported norm is the true one at the returned point.
    g = problem.evaluate(res.u, 1)[1]
    assert res.grad_norm == np.max(np.abs(g)) and res.grad_norm <= gtol
    assert res.x.shape == (len(problem.X), 3)
    np.testing.assert_array_equal(res.x, problem.full(res.u))


def test_spring_network_known_minimum():
    problem, u0, Y = triangle_patch()
    r_lb = lbfgs(problem, u0, gtol_abs=1e-10)
    r_fi = fire(problem, u0, gtol_abs=1e-8)
    check_converged(problem, r_lb, 1e-10, "lbfgs")
    check_converged(problem, r_fi, 1e-8, "fire")
    Y3 = np.column_stack([Y, np.zeros(len(Y))])
    np.testing.assert_allclose(r_lb.x, Y3, atol=1e-6)
    np.testing.assert_allclose(r_fi.x, Y3, atol=1e-6)
    assert r_lb.energy < 1e-14 and r_fi.energy < 1e-14


def test_frustrated_network_same_minimum(patch):
    problem, u0 = patch
    r_lb = lbfgs(problem, u0, gtol_abs=1e-8)
    r_fi = fire(problem, u0, gtol_abs=1e-8)
    check_converged(problem, r_lb, 1e-8, "lbfgs")
    check_converged(problem, r_fi, 1e-8, "fire")
    assert r_lb.energy > 1e-4  # prestressed: the minimum is not the trivial E = 0
    np.testing.assert_allclose(r_fi.x, r_lb.x, atol=1e-6)
    assert r_fi.energy == pytest.approx(r_lb.energy, rel=1e-9)


def test_lbfgs_energy_roundoff_floor(patch):
    # With E ~ 1e-3 at the minimum, energy decreases below ~1e-18 are round-off, so the
    # L-BFGS-B line search fails near |g| ~ 5e-10: it must say so (status 2), not claim
    # convergence, and not stop early on the relative energy decrease.
    problem, u0 = patch
    res = lbfgs(problem, u0, gtol_abs=1e-12)
    assert res.status == 2 and not res.converged
    assert res.message.startswith(RelaxResult.STATUS_MESSAGES[2]) and "L-BFGS-B" in res.message
    assert 1e-12 < res.grad_norm < 1e-8
    # FIRE uses the energy only for the record, so it goes lower.
    assert fire(problem, u0, gtol_abs=1e-10).converged


def test_rosenbrock_lbfgs():
    res = lbfgs(Rosenbrock(), np.array([-1.2, 1.0]), gtol_abs=1e-10)
    assert res.converged and res.grad_norm <= 1e-10
    # Default scipy ftol would stop around |g| ~ 1e-5; reaching 1e-10 shows it is off.
    np.testing.assert_allclose(res.u, [1.0, 1.0], atol=1e-8)
    np.testing.assert_allclose(res.x, [[1.0, 1.0, 0.0]], atol=1e-8)


def test_rosenbrock_fire():
    res = fire(Rosenbrock(), np.array([-1.2, 1.0]), gtol_abs=1e-8)
    assert res.converged, res.message
    np.testing.assert_allclose(res.u, [1.0, 1.0], atol=1e-6)


@pytest.mark.parametrize("method, maxiter", [("lbfgs", 3), ("fire", 20)])
def test_maxiter_stop(patch, method, maxiter):
    problem, u0 = patch
    res = METHODS[method](problem, u0, gtol_abs=1e-10, maxiter=maxiter)
    assert not res.converged
    assert res.status == 1 and res.message.startswith(RelaxResult.STATUS_MESSAGES[1])
    assert res.nit == maxiter and len(res.history) == maxiter + 1
    assert res.grad_norm > 1e-10


@pytest.mark.parametrize("method", METHODS)
def test_callback_stop(patch, method):
    problem, u0 = patch
    seen = []

    def callback(info):
        seen.append((info.nit, info.energy, info.grad_norm, info.x.copy()))
        return np.bool_(info.nit == 4)  # numpy booleans count as True too

    res = METHODS[method](problem, u0, callback=callback)
    assert res.status == 3 and res.message == RelaxResult.STATUS_MESSAGES[3]
    assert not res.converged
    assert res.nit == 4 and [s[0] for s in seen] == [1, 2, 3, 4]
    np.testing.assert_array_equal(res.x, seen[-1][3])
    assert res.energy == seen[-1][1] and res.grad_norm == seen[-1][2]
    np.testing.assert_array_equal(res.history["energy"][1:], [s[1] for s in seen])


@pytest.mark.parametrize("method", METHODS)
def test_history(patch, method):
    problem, u0 = patch
    calls = []
    hist = History()
    res = METHODS[method](problem, u0, gtol_abs=1e-8, callback=calls.append, history=hist)
    assert res.history is hist
    assert len(calls) == res.nit and len(hist) == res.nit + 1  # row 0 is the start
    h = hist.as_dict()
    assert h["energy"][0] == problem.evaluate(u0, 0)[0]
    assert h["energy"][-1] == res.energy and h["grad_norm"][-1] == res.grad_norm
    assert h["energy"][-1] < h["energy"][0]
    assert np.all(np.diff(h["time"]) >= 0)
    assert np.all(np.isnan(h["radius"])) and np.all(np.isnan(h["shift"]))


def test_converged_start_takes_no_step(patch):
    problem, u0 = patch
    u = lbfgs(problem, u0, gtol_abs=1e-11).u
    for f in METHODS.values():
        res = f(problem, u, gtol_abs=1e-8)
        assert res.status == 0 and res.nit == 0 and len(res.history) == 1
        np.testing.assert_array_equal(res.u, u)


@pytest.mark.parametrize("method", METHODS)
def test_nonfinite_start_raises(patch, method):
    problem, u0 = patch
    bad = u0.copy()
    bad[3] = np.nan
    with pytest.raises(ValueError, match="u0"):
        METHODS[method](problem, bad)
    with pytest.raises(ValueError, match="energy is non-finite"):
        METHODS[method](NanAfter(problem, 0), u0)
    with pytest.raises(ValueError, match="shape"):
        METHODS[method](problem, u0[:-1])


@pytest.mark.parametrize("method", METHODS)
def test_nonfinite_midrun_status_4(patch, method):
    problem, u0 = patch
    res = METHODS[method](NanAfter(problem, 10), u0)
    assert res.status == 4 and not res.converged
    assert "energy is non-finite" in res.message
    assert 1 <= res.nit < 10
    # The last finite state is returned, never NaN.
    assert np.isfinite(res.energy) and np.all(np.isfinite(res.x))
    assert res.energy == problem.evaluate(res.u, 0)[0]
    assert len(res.history) == res.nit + 1 and np.all(np.isfinite(res.history["energy"]))


def test_fire_dt_argument(patch):
    # An explicit dt is used: a far too small one cannot converge in the same budget.
    problem, u0 = patch
    assert fire(problem, u0, gtol_abs=1e-8, maxiter=1000).converged
    res = fire(problem, u0, gtol_abs=1e-8, maxiter=1000, dt=1e-4, dt_max=1e-4)
    assert res.status == 1
    # Without a Hessian the default dt is 0.1, which suits unit springs.
    assert fire(NoHessian(problem), u0, gtol_abs=1e-8, maxiter=1000).converged
    with pytest.raises(ValueError, match="dt"):
        fire(problem, u0, dt=-1.0)


def fire_reference(problem, u, dt, nsteps):
    """FIRE written out per coordinate from the step list of Bitzek et al. (2006)."""
    n, dt_max, alpha, npos = len(u), 10 * dt, 0.1, 0
    x, v = [float(c) for c in u], [0.0] * n
    F = [-c for c in problem.evaluate(np.array(x), 1)[1]]
    for _ in range(nsteps):
        for k in range(n):  # MD: semi-implicit Euler with unit masses
            v[k] += dt * F[k]
            x[k] += dt * v[k]
        F = [-c for c in problem.evaluate(np.array(x), 1)[1]]
        P = sum(f * w for f, w in zip(F, v))  # F1
        vn, fn = sum(w * w for w in v) ** 0.5, sum(f * f for f in F) ** 0.5
        v = [(1 - alpha) * w + alpha * vn * f / fn for w, f in zip(v, F)]  # F2
        if P > 0:
            npos += 1
            if npos > 5:  # F3
                dt, alpha = min(1.1 * dt, dt_max), 0.99 * alpha
        else:  # F4
            npos, dt, alpha, v = 0, 0.5 * dt, 0.1, [0.0] * n
    return np.array(x)


@pytest.mark.parametrize("dt", [0.05, 0.3])  # 0.3: dt_max = 3 is unstable, so F4 resets occur
def test_fire_matches_reference(patch, dt):
    problem, u0 = patch
    res = fire(problem, u0, gtol_abs=0.0, maxiter=60, dt=dt)
    assert res.status == 1
    np.testing.assert_allclose(res.u, fire_reference(problem, u0, dt, 60), rtol=0, atol=1e-12)
