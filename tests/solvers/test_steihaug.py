"""Steihaug-Toint truncated CG: region, interior Newton step, boundary on indefinite Hessians,
Cauchy decrease, forcing terms."""


import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from networks import clamped_network, extremes, network, rhs, spring_hessian
from scipy.optimize import brentq

from springfem.solvers.krylov import KrylovFactor, SteihaugSubproblem, rigid_body_modes

# -- SteihaugSubproblem --------------------------------------------------------------------


def _exact_tr(H, g, radius):
    """Global minimiser of g.p + 1/2 p.H.p on |p| <= radius by eigen-decomposition.

    Eigenvalues below 1e-10 of the largest count as zero, and so do the components of g
    along them below 1e-10 |g|: the singular case (rigid modes) stays exact.
    """
    w, Q = la.eigh(H)
    w[np.abs(w) < 1e-10 * np.abs(w).max()] = 0.0
    gh = Q.T @ g
    gh[(w == 0) & (np.abs(gh) < 1e-10 * np.linalg.norm(g))] = 0.0
    lo = max(0.0, -w[0])

    def step(lam):
        den = w + lam
        return -np.divide(gh, den, out=np.zeros_like(gh), where=den != 0)

    if lo == 0 and not np.any(gh[w == 0]) and np.linalg.norm(step(0.0)) <= radius:
        return Q @ step(0.0)  # interior
    if lo > 0 and not np.any(gh[w == w[0]]) and np.linalg.norm(step(lo)) <= radius:
        p = step(lo)  # hard case: fill up to the boundary along the bottom mode
        p[0] = np.sqrt(radius ** 2 - p @ p)
        return Q @ p
    def phi(lam):
        return np.linalg.norm(step(lam)) - radius

    gap = 1e-3 * (1.0 + lo)
    while phi(lo + gap) <= 0:  # |p(lam)| decreases from infinity at lam = lo
        gap *= 1e-3
    lam = brentq(phi, lo + gap, lo + np.linalg.norm(g) / radius + 1.0, xtol=1e-300,
                 rtol=1e-15, maxiter=500)
    return Q @ step(lam)


def _model(H, g, p):
    return g @ p + 0.5 * p @ (H @ p)


def _cauchy_model(H, g, radius):
    gn = np.linalg.norm(g)
    gHg = g @ (H @ g)
    tau = 1.0 if gHg <= 0 else min(1.0, gn ** 3 / (radius * gHg))
    return _model(H, g, -tau * radius / gn * g)


def _tr_cases():
    """(name, H as CSR, g) for SPD, indefinite and singular (free sheet) Hessians."""
    A = clamped_network((5, 5, 3), seed=4)[0]
    n = A.shape[0]
    lo, _, hi = extremes(la.eigvalsh(A.toarray()))
    g = rhs(n, 5)
    x, springs = network((5, 5, 3), seed=6)
    F = spring_hessian(x, springs, 6)
    gf = rhs(F.shape[0], 7)
    gf -= rigid_body_modes(x) @ np.linalg.lstsq(rigid_body_modes(x), gf, rcond=None)[0]
    I = sp.identity(n, format="csr")
    return [("spd", A, g), ("indefinite", (A - (lo + 0.05 * (hi - lo)) * I).tocsr(), g),
            ("one-negative", (A - 1.5 * lo * I).tocsr(), g), ("singular", F, gf)]


@pytest.fixture(scope="module")
def tr_cases():
    return _tr_cases()


@pytest.mark.slow
def test_steihaug_step_stays_in_the_region(tr_cases):
    for _, H, g in tr_cases:
        sub = SteihaugSubproblem(KrylovFactor())
        for radius in (1e-3, 0.1, 1.0, 10.0, 1e4):
            p, hits, shift = sub.solve(H, g, radius)
            assert np.linalg.norm(p) <= radius * (1 + 1e-10)
            assert shift >= 0
            if hits:
                assert np.linalg.norm(p) == pytest.approx(radius, rel=1e-10)


def test_steihaug_interior_step_is_the_newton_step(tr_cases):
    _, H, g = tr_cases[0]
    sub = SteihaugSubproblem(KrylovFactor(), forcing=1e-12)
    p, hits, shift = sub.solve(H, g, 1e6)
    newton = spla.spsolve(H.tocsc(), -g)
    assert not hits
    assert shift < 1e-10
    assert np.linalg.norm(p - newton) <= 1e-9 * np.linalg.norm(newton)


@pytest.mark.slow
def test_steihaug_hits_the_boundary_for_indefinite_hessians(tr_cases):
    # With one negative eigenvalue the loose default forcing term may stop CG in the
    # interior before it meets the negative curvature: ask for an accurate solve there.
    for (name, H, g), forcing in zip(tr_cases[1:3], ("superlinear", 1e-12)):
        sub = SteihaugSubproblem(KrylovFactor(), forcing=forcing)
        p, hits, shift = sub.solve(H, g, 1e3)
        assert hits, name
        assert np.linalg.norm(p) == pytest.approx(1e3, rel=1e-10)
        assert shift > 0  # the preconditioner needed a shift


RADII = (1e-3, 1e-2, 0.3, 1.0, 3.0, 30.0, 100.0, 1e4)


@pytest.mark.slow
@pytest.mark.parametrize("forcing", ["superlinear", 1e-12])
def test_steihaug_decrease_at_least_cauchy(tr_cases, forcing):
    for name, H, g in tr_cases:
        sub = SteihaugSubproblem(KrylovFactor(), forcing=forcing)
        for radius in RADII:
            p, _, _ = sub.solve(H, g, radius)
            assert _model(H, g, p) <= _cauchy_model(H, g, radius) * (1 - 1e-12), (name, radius)


def test_steihaug_without_safeguard_can_lose_to_cauchy(tr_cases):
    # Why the safeguard exists: the preconditioned first direction -M g is not -g.
    _, H, g = tr_cases[0]
    sub = SteihaugSubproblem(KrylovFactor(), cauchy_safeguard=False)
    p, hits, _ = sub.solve(H, g, 1e-2)
    assert hits and _model(H, g, p) > _cauchy_model(H, g, 1e-2)


@pytest.mark.slow
@pytest.mark.parametrize("forcing", ["superlinear", 1e-12])
def test_steihaug_model_value_near_the_exact_solution(tr_cases, forcing):
    for name, H, g in tr_cases:
        if name == "one-negative" and forcing == "superlinear":
            continue  # may stop in the interior, see the boundary test
        Hd = H.toarray()
        sub = SteihaugSubproblem(KrylovFactor(), forcing=forcing)
        for radius in RADII:
            m = _model(H, g, sub.solve(H, g, radius)[0])
            m_exact = _model(Hd, g, _exact_tr(Hd, g, radius))
            assert m_exact <= m + 1e-12 * abs(m_exact)  # the exact minimiser is no worse
            bound = 0.5 if name in ("spd", "singular") else 0.35
            assert m <= bound * m_exact, (name, radius, m / m_exact)


def test_steihaug_forcing_terms():
    H = clamped_network((24, 24, 2), seed=2)[0]
    g = rhs(H.shape[0])
    g *= 1e-2 / np.linalg.norm(g)  # |g| = 1e-2: eta = 0.1 (superlinear), 0.01 (quadratic)
    res, its = {}, {}
    for forcing in ("superlinear", "quadratic", 0.5):
        sub = SteihaugSubproblem(KrylovFactor(), forcing=forcing, cauchy_safeguard=False)
        p, hits, _ = sub.solve(H, g, 1e6)
        assert not hits
        res[forcing] = np.linalg.norm(H @ p + g) / 1e-2
        its[forcing] = sub.last_iterations
    assert res["superlinear"] <= 0.1 and res["quadratic"] <= 0.01 and res[0.5] <= 0.5
    assert its[0.5] < its["superlinear"] < its["quadratic"]
    with pytest.raises(ValueError, match="forcing"):
        SteihaugSubproblem(KrylovFactor(), forcing="cubic")


def test_steihaug_counts_preconditioner_setups_and_zero_gradient(tr_cases):
    _, H, g = tr_cases[0]
    f = KrylovFactor()
    sub = SteihaugSubproblem(f)
    sub.solve(H, g, 1.0)
    sub.solve(H, 0.5 * g, 1.0)
    assert sub.nfactor == f.nfactor == 2
    assert f.nanalyze == 1  # same H: the hierarchy is reused
    p, hits, shift = sub.solve(H, np.zeros_like(g), 1.0)
    assert not np.any(p) and not hits and shift == 0.0
