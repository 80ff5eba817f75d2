"""Lagged preconditioner: M-norm trust region, CG recurrences, shift ladder, refresh rule."""

import numpy as np
import pytest
import scipy.sparse as sp

import springfem
from springfem.solvers import linalg
from springfem.solvers.lagged import (
    LADDER,
    SHIFT_START,
    LaggedNewtonCG,
    LaggedPreconditioner,
    steihaug,
)
from springfem.solvers.starts import flat_start

DIRECT = "cholmod" if linalg.have_cholmod() else "scipy"


def _sym(n, seed, lowest):
    """A random sparse symmetric matrix with known lowest eigenvalue ``lowest``."""
    rng = np.random.default_rng(seed)
    A = sp.random(n, n, density=0.2, random_state=rng)
    A = (A + A.T).toarray() + 8 * np.eye(n)
    w = np.linalg.eigvalsh(A)
    return sp.csr_matrix(A + (lowest - w[0]) * np.eye(n))


def _M(pre):
    """The preconditioner matrix M = (H_j + sigma I) / c, built directly."""
    H = pre._H.toarray()
    return (H + pre.sigma * np.eye(len(H))) / pre.c


@pytest.mark.parametrize("lowest", [1.0, -0.5])
def test_shift_ladder_takes_the_first_factorisable_rung(lowest):
    H = _sym(40, 0, lowest)
    pre = LaggedPreconditioner(linalg.make_factor(DIRECT))
    pre.refresh(H)
    scale = np.max(np.abs(H.diagonal()))
    rung = pre.sigma / (SHIFT_START * scale)
    assert np.log(rung) / np.log(LADDER) == pytest.approx(round(np.log(rung) / np.log(LADDER)))
    # Positive definite with this shift, not with the rung below (unless it is the first).
    assert lowest + pre.sigma > 0
    if rung > 1.5:
        assert lowest + pre.sigma / LADDER <= 0
    else:
        assert lowest > 0


def test_preconditioner_applies_the_scaled_inverse():
    H = _sym(30, 1, -0.3)
    pre = LaggedPreconditioner(linalg.make_factor(DIRECT))
    pre.refresh(H)
    r = np.random.default_rng(2).standard_normal(30)
    np.testing.assert_allclose(_M(pre) @ pre.apply(r), r, rtol=1e-9, atol=1e-9)
    p = np.random.default_rng(3).standard_normal(30)
    assert pre.norm(p) == pytest.approx(np.sqrt(p @ _M(pre) @ p), rel=1e-12)


@pytest.mark.parametrize("lowest", [0.5, -0.5])
@pytest.mark.parametrize("maxiter", [1, 2, 5, 12])
def test_m_norm_recurrences_match_direct_computation(lowest, maxiter):
    # The preconditioner from another matrix (lagged); the model on the current H.
    H0 = _sym(50, 4, 2.0)
    H = _sym(50, 5, lowest)
    pre = LaggedPreconditioner(linalg.make_factor(DIRECT))
    pre.refresh(H0)
    M = _M(pre)
    g = np.random.default_rng(6).standard_normal(50)
    p, hits, its, pMp, _, _ = steihaug(H, g, 1e6, pre.apply, maxiter, eta_max=1e-14)
    assert its <= maxiter
    assert pMp == pytest.approx(p @ M @ p, rel=1e-9)


@pytest.mark.parametrize("lowest", [0.5, -0.5])
def test_steps_respect_the_m_norm_region(lowest):
    H0 = _sym(50, 7, 1.0)
    H = _sym(50, 8, lowest)
    g = np.random.default_rng(9).standard_normal(50)
    for radius in (1e-3, 1e-2, 0.1, 1.0, 10.0):
        sub = LaggedNewtonCG(linalg.make_factor(DIRECT), maxiter=200)
        sub.precond.refresh(H0)
        p, hits, _ = sub.solve(H, g, radius)
        M = _M(sub.precond)
        pm = np.sqrt(p @ M @ p)
        assert pm <= radius * (1 + 1e-9)
        assert sub.norm(p) == pytest.approx(pm, rel=1e-9)
        if hits:
            assert pm == pytest.approx(radius, rel=1e-9)
        else:  # interior: the forcing term of the residual is met
            gn = np.linalg.norm(g)
            assert np.linalg.norm(g + H @ p) <= min(0.1, np.sqrt(gn)) * gn
        # The model decreases at least as much as along -M^{-1} g to the boundary or its
        # minimum (the preconditioned Cauchy point), computed directly.
        d = -np.linalg.solve(M, g)
        dHd, gd, dn = d @ H @ d, g @ d, np.sqrt(d @ M @ d)
        tmax = radius / dn
        t = tmax if dHd <= 0 else min(tmax, -gd / dHd)
        cauchy = t * gd + 0.5 * t * t * dHd
        assert g @ p + 0.5 * p @ H @ p <= cauchy + 1e-12 * abs(cauchy)


def test_negative_curvature_exit_reaches_the_boundary():
    H = sp.csr_matrix(np.diag([1.0, 2.0, -1.0]))
    sub = LaggedNewtonCG(linalg.make_factor(DIRECT))
    g = np.array([1.0, 1.0, 1e-3])
    p, hits, sigma = sub.solve(H, g, 0.5)
    assert hits and sigma > 1.0  # the preconditioner needed a shift above the eigenvalue
    assert sub.norm(p) == pytest.approx(0.5, rel=1e-9)
    assert g @ p + 0.5 * p @ H @ p < 0


class _Recorder:
    """A direct factor recording the shifts it is asked to factorise with."""

    name = DIRECT

    def __init__(self):
        self.inner = linalg.make_factor(DIRECT)
        self.shifts = []

    @property
    def nfactor(self):
        return self.inner.nfactor

    @property
    def nsolve(self):
        return self.inner.nsolve

    def factor(self, A, shift=0.0):
        self.shifts.append(shift)
        self.inner.factor(A, shift)

    def solve(self, b):
        return self.inner.solve(b)


def test_refresh_only_after_many_iterations():
    H = _sym(60, 10, 1.0)
    g = np.random.default_rng(11).standard_normal(60)
    f = _Recorder()
    sub = LaggedNewtonCG(f, refresh=3, maxiter=100)
    sub.solve(H, g, 1e6)
    assert len(f.shifts) == 1
    # The same matrix: the factor is exact up to its tiny shift, one or two iterations.
    sub.solve(H, g, 1e6)
    assert len(f.shifts) == 1 and sub.last_iterations <= 3
    # A different matrix needs more than `refresh` iterations: the next call refactorises.
    H2 = _sym(60, 12, 0.05)
    sub.solve(H2, g, 1e6)
    assert sub.last_iterations > 3 and len(f.shifts) == 1
    sub.solve(H2, g, 1e6)
    assert len(f.shifts) == 2
    # A later ladder starts a quarter below the last success.
    assert f.shifts[1] == pytest.approx(max(f.shifts[0] / LADDER * np.max(H2.diagonal())
                                            / np.max(H.diagonal()),
                                            SHIFT_START * np.max(H2.diagonal())))


def test_default_newton_reaches_a_minimum_in_fewer_factorisations(sheet):
    lat, model, x0 = sheet
    exact = springfem.relax(model, x0, gtol=1e-9, subproblem="exact")
    cg = springfem.relax(model, x0, gtol=1e-9)
    for res in (exact, cg):
        assert res.converged
        lowest = np.linalg.eigvalsh(model.hessian(res.x).toarray())[0]
        assert lowest > -1e-7  # a minimum: only the rigid-body zeros remain
        assert np.ptp(res.x[:, 2]) > 1e-2  # buckled out of plane
    assert cg.nfactor < exact.nfactor / 2
    assert cg.nsolve > cg.nfactor


def test_subproblem_option_reaches_the_driver(sheet, method_calls):
    from springfem.energy.problem import Problem
    from springfem.solvers.methods import factor_and_subproblem

    _, model, x0 = sheet
    cases = (("exact", DIRECT), ("cg", DIRECT), ("exact", "krylov"), ("cg", "krylov"))
    made = []
    for kind, backend in cases:
        springfem.relax(model, x0, subproblem=kind, backend=backend, maxiter=1)
        made.append(type(factor_and_subproblem(backend, {"subproblem": kind},
                                               Problem(model, x0))[1]).__name__)
    assert [(c["subproblem"], c["backend"]) for c in method_calls] == list(cases)
    assert made == ["DirectSubproblem", "LaggedNewtonCG", "SteihaugSubproblem",
                    "LaggedNewtonCG"]
    with pytest.raises(ValueError, match="subproblem"):
        springfem.relax(model, x0, subproblem="dogleg")


def test_refresh_and_cg_iterations_options_reach_the_subproblem(sheet, method_calls):
    from springfem.energy.problem import Problem
    from springfem.solvers.methods import factor_and_subproblem

    _, model, x0 = sheet
    springfem.relax(model, x0, refresh=7, cg_iterations=11, maxiter=1)
    (call,) = method_calls
    assert (call["refresh"], call["cg_iterations"]) == (7, 11)
    _, sub = factor_and_subproblem(DIRECT, {"refresh": 7, "cg_iterations": 11},
                                   Problem(model, x0))
    assert (sub.refresh, sub.maxiter) == (7, 11)


# -- flow steps by PCG -------------------------------------------------------------------


def test_shifted_pcg_solves_to_tolerance_and_lags_its_factor():
    from springfem.solvers.lagged import ShiftedPCG

    H = _sym(60, 13, -0.5)
    b = np.random.default_rng(14).standard_normal(60)
    f = _Recorder()
    solver = ShiftedPCG(f, rtol=1e-10)
    for s in (1.0, 1.5, 3.0, 12.0, 4.0):  # within 4x of the factor's shift, or not
        solver.prepare(H, s)
        x = solver.solve(b)
        A = H.toarray() + s * np.eye(60)
        assert np.linalg.norm(A @ x - b) <= 1e-10 * np.linalg.norm(b)
    assert f.shifts == [1.0, 12.0]
    with pytest.raises(linalg.NotPositiveDefinite):  # H + 0.3 I is indefinite: refactorised
        solver.prepare(H, 0.3)
    solver.prepare(H, 1.0)
    solver.prepare(H, 0.3)  # within 4x: no factorisation, CG finds the negative curvature
    with pytest.raises(linalg.NotPositiveDefinite):
        solver.solve(b)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_flow_pcg_steps_land_where_direct_steps_do(seed):
    from springfem.analysis.geometry import kabsch

    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(6, 6, seed=seed))
    model = springfem.Model(lat, bending="paper")
    x0 = flat_start(lat, 1e-3, seed=seed)
    direct = springfem.relax(model, x0, method="flow", gtol=1e-9, steps="direct")
    pcg = springfem.relax(model, x0, method="flow", gtol=1e-9, steps="pcg")
    assert direct.converged and pcg.converged
    assert kabsch(pcg.x, direct.x)[2] < 1e-6
    assert pcg.nfactor < direct.nfactor / 3 and pcg.nflow == direct.nflow
    # the default on a sheet this small (108 unknowns) factorises every step, as direct does
    auto = springfem.relax(model, x0, method="flow", gtol=1e-9)
    assert 3 * lat.n_nodes < springfem.solvers.flow.PCG_MIN_UNKNOWNS
    assert (auto.nfactor, auto.nflow) == (direct.nfactor, direct.nflow)
    with pytest.raises(ValueError, match="steps"):
        springfem.relax(model, x0, method="flow", steps="exact")


# -- the projected-element preconditioner ---------------------------------------------------


def test_projected_preconditioner_factorises_the_projected_hessian_at_each_refresh(
        sheet, monkeypatch, method_calls):
    from springfem.energy.problem import Problem

    _, model, x0 = sheet
    seen = []
    real = Problem.projected_hessian

    def recording(self, u, which="all"):
        P = real(self, u, which)
        seen.append((which, P))
        return P

    monkeypatch.setattr(Problem, "projected_hessian", recording)
    refreshed = []
    real_refresh = LaggedPreconditioner.refresh

    def refresh(self, H, shift=0.0, bump=False):
        refreshed.append(H)
        return real_refresh(self, H, shift, bump)

    monkeypatch.setattr(LaggedPreconditioner, "refresh", refresh)
    for kind, which in (("projected", "all"), ("projected-bars", "bars")):
        seen.clear()
        refreshed.clear()
        res = springfem.relax(model, x0, gtol=1e-9, preconditioner=kind)
        assert method_calls[-1]["preconditioner"] == kind
        assert res.converged
        lowest = np.linalg.eigvalsh(model.hessian(res.x).toarray())[0]
        assert lowest > -1e-7 and np.ptp(res.x[:, 2]) > 1e-2  # a buckled minimum
        # every factor the preconditioner made is a projected Hessian of its kind
        assert len(seen) >= 1 and all(any(A is P for _, P in seen) for A in refreshed)
        assert {w for w, _ in seen} == {which}
        if which == "all":
            for _, P in seen:
                assert np.linalg.eigvalsh(P.toarray())[0] > -1e-12
    seen.clear()
    springfem.relax(model, x0, gtol=1e-9)
    assert seen == []  # the default, on 192 unknowns: the shifted Hessian itself


def test_projected_preconditioner_refuses_what_it_cannot_serve(sheet):
    from springfem.analysis import periodic
    from springfem.energy.problem import Problem
    from springfem.lattices import cells
    from springfem.solvers.methods import factor_and_subproblem

    _, model, x0 = sheet
    with pytest.raises(ValueError, match="does not combine with subproblem 'exact'"):
        springfem.relax(model, x0, subproblem="exact", preconditioner="projected")
    with pytest.raises(ValueError, match="preconditioner"):
        springfem.relax(model, x0, preconditioner="abs")
    _, sub = factor_and_subproblem(DIRECT, {"preconditioner": "projected"}, Problem(model, x0))
    with pytest.raises(ValueError, match="needs the unknowns u"):
        sub.solve(model.hessian(x0), model.gradient(x0), 1.0)
    cell = periodic.PeriodicProblem(cells.equilateral_cell((2, 2)))
    with pytest.raises(ValueError, match="PeriodicProblem does not give"):
        factor_and_subproblem(DIRECT, {"preconditioner": "projected"}, cell)


def test_the_automatic_preconditioner_projects_the_bars_of_large_problems(sheet, monkeypatch):
    from springfem.analysis import periodic
    from springfem.energy.problem import Problem
    from springfem.lattices import cells
    from springfem.solvers import methods

    _, model, x0 = sheet
    problem = Problem(model, x0)
    assert problem.n < methods.PROJECTED_MIN_UNKNOWNS
    for given in (None, "auto"):
        _, sub = methods.factor_and_subproblem(DIRECT, {"preconditioner": given}, problem)
        assert sub.matrix is None
    monkeypatch.setattr(methods, "PROJECTED_MIN_UNKNOWNS", problem.n)
    _, sub = methods.factor_and_subproblem(DIRECT, {}, problem)
    assert sub.matrix.func == problem.projected_hessian and sub.matrix.keywords == {
        "which": "bars"}
    _, sub = methods.factor_and_subproblem(DIRECT, {"preconditioner": "shifted"}, problem)
    assert sub.matrix is None
    _, exact = methods.factor_and_subproblem(DIRECT, {"subproblem": "exact"}, problem)
    assert type(exact).__name__ == "DirectSubproblem"
    # a problem without element Hessians keeps the shifted factor
    cell = periodic.PeriodicProblem(cells.equilateral_cell((4, 4)))
    monkeypatch.setattr(methods, "PROJECTED_MIN_UNKNOWNS", 1)
    _, sub = methods.factor_and_subproblem(DIRECT, {}, cell)
    assert sub.matrix is None
