"""The multilevel start of Newton, the per-iteration record and the warning at maxiter."""

import warnings

import numpy as np
import pytest

import springfem
import springfem.solvers.methods as methods
from springfem.energy.constraints import Constraints
from springfem.energy.potentials import radial
from springfem.errors import ConvergenceWarning, InputError
from springfem.lattices import equilateral
from springfem.lattices.lattice import Lattice
from springfem.solvers.result import History


def prestrained(n=20, grow=0.15, seed=0):
    """An n x n sheet whose rest lengths grow as 1 + grow (r / R)^2 towards the rim (a
    saddle-forming, non-Euclidean metric), paper bending, and a flat start with noise."""
    lat = equilateral(n, n)
    x = lat.points - lat.points.mean(axis=0)
    R = 0.5 * np.ptp(x[:, 0])
    mid = 0.5 * (x[lat.springs[:, 0]] + x[lat.springs[:, 1]])
    d = np.linalg.norm(x[lat.springs[:, 1]] - x[lat.springs[:, 0]], axis=1)
    rest = d * (1 + grow * np.sum(mid[:, :2] ** 2, axis=1) / R ** 2)
    sheet = Lattice(lat.points, lat.triangles, lat.springs, rest, 1.0, a=lat.a)
    x0 = sheet.points + 1e-2 * np.random.default_rng(seed).standard_normal(sheet.points.shape)
    return springfem.Model(sheet, "paper"), x0


@pytest.fixture(scope="module")
def runs():
    model, x0 = prestrained()
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        direct = springfem.relax(model, x0, maxiter=3000)
        multi = springfem.relax(model, x0, multilevel=True)
    return model, x0, direct, multi


def _lowest_eigenvalue(model, x):
    H = model.evaluate(x, 2)[2].toarray()
    return np.linalg.eigvalsh(H)[6]  # past the six rigid motions of a free sheet


def test_multilevel_finds_a_minimum_in_far_fewer_fine_iterations(runs):
    model, _, direct, multi = runs
    assert direct.converged and multi.converged
    assert multi.nit < direct.nit / 3
    assert [lv["nodes"] for lv in multi.levels] == sorted(lv["nodes"] for lv in multi.levels)
    assert all(lv["converged"] for lv in multi.levels)
    assert multi.levels[-1]["nodes"] < model.n_nodes / 2
    scale = np.max(np.abs(model.evaluate(multi.x, 2)[2].diagonal()))
    assert _lowest_eigenvalue(model, multi.x) > -1e-9 * scale
    # the shape is found, not just any state: the sheet leaves the plane as a saddle does
    assert np.ptp(multi.x[:, 2]) > 0.1 * np.ptp(multi.x[:, 0])


def test_newton_ends_fast_inside_the_basin_after_the_multilevel_start(runs):
    h = runs[3].history
    g = h["grad_norm"]
    # the last steps are full Newton steps inside the region, and the last one cuts the
    # gradient by far more than any linear rate would (superlinear convergence)
    assert h.exits()[-3:] == ["interior"] * 3
    assert np.all(np.diff(g[-4:]) < 0)
    assert g[-1] < 1e-2 * g[-2]


def test_every_level_gets_the_solver_settings(monkeypatch):
    model, x0 = prestrained(n=16)
    seen = []
    real = methods.newton

    def recording(problem, u0, subproblem, **kw):
        seen.append((problem.n, type(subproblem).__name__, kw["maxiter"], kw["radius"],
                     kw["escape_saddles"]))
        return real(problem, u0, subproblem, **kw)

    monkeypatch.setattr(methods, "newton", recording)
    res = springfem.relax(model, x0, multilevel=True, subproblem="exact", maxiter=900,
                          radius=0.4, escape_saddles=True)
    assert len(seen) == len(res.levels) + 1 >= 2
    assert {s[1:] for s in seen} == {("DirectSubproblem", 900, 0.4, True)}
    assert seen[-1][0] == 3 * model.n_nodes and seen[0][0] < seen[-1][0]


def test_constrained_nodes_stay_put_at_every_level():
    model, x0 = prestrained(n=16)
    rim = np.flatnonzero(model.lattice.boundary_nodes())[::3]
    res = springfem.relax(model, x0, constraints=Constraints(fixed=rim), multilevel=True)
    assert res.converged
    np.testing.assert_array_equal(res.x[rim], x0[rim])


def test_multilevel_refuses_what_it_cannot_coarsen():
    model, x0 = prestrained(n=8)
    squeeze = radial(np.arange(model.n_nodes), 0.1)
    with pytest.raises(InputError, match="springs and hinges only"):
        springfem.relax(model.with_terms([squeeze]), x0, multilevel=True)


def test_a_run_stopped_at_maxiter_says_so():
    model, x0 = prestrained(n=8)
    with pytest.warns(ConvergenceWarning, match="maxiter = 3 iterations"):
        res = springfem.relax(model, x0, maxiter=3)
    assert res.status == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        assert springfem.relax(model, x0).converged


def test_the_history_records_each_step(runs):
    h = runs[2].history
    E, rho, inner = h["energy"], h["rho"], h["inner"]
    exits = h.exits()
    assert exits[0] is None and set(exits[1:]) <= set(History.EXITS)
    taken = np.diff(E) != 0
    # a step is taken exactly when its ratio of actual to predicted decrease exceeds eta
    np.testing.assert_array_equal(taken, rho[1:] > 1e-4)
    assert np.all(inner[1:][np.array(exits[1:]) != "saddle"] >= 1)
    # the exits are those PCG can have on this sheet: both inside and on the boundary
    assert {"interior", "boundary"} <= set(exits[1:])


def test_coarse_models_keep_the_bending_kind_scaled_with_the_spacing():
    from springfem.lattices.coarsen import coarsen
    from springfem.solvers.multilevel import coarse_model

    model, _ = prestrained(n=12)
    c = coarsen(model.lattice).lattice
    scale = (c.a / model.lattice.a) ** 2
    assert scale > 2  # the coarse spacing is about twice the fine one
    paper = coarse_model(model, c)
    assert paper.bending == "paper" and paper.C == pytest.approx(model.C * scale, rel=1e-12)
    dihedral = springfem.Model(model.lattice, "dihedral", k_theta=0.02)
    cd = coarse_model(dihedral, c)
    assert cd.bending == "dihedral" and cd.n_hinges == len(c.hinges())
    np.testing.assert_allclose(cd.k_theta, 0.02 * scale, rtol=1e-12)
    np.testing.assert_allclose(cd.theta0, 0.0, atol=1e-12)  # its own flat rest angles
    bent = springfem.Model(model.lattice, "dihedral", k_theta=0.02, theta0=0.3)
    np.testing.assert_allclose(coarse_model(bent, c).theta0, 0.3)
    assert coarse_model(springfem.Model(model.lattice), c).n_hinges == 0
