"""Relaxation: convergence, agreement between minimisers and backends, constraints, flow."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import springfem
from springfem.analysis.geometry import kabsch
from springfem.solvers import linalg
from springfem.solvers.starts import flat_start, relaxed_flat

BACKENDS = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])


def _aligned_distance(x, y):
    """Max node distance between x and y after the best rigid motion of x onto y."""
    R, t, _ = kabsch(x, y)
    return float(np.max(np.linalg.norm(x @ R.T + t - y, axis=1)))


@pytest.fixture(scope="module")
def random_sheet():
    """Random 8 x 8 sheet with edge springs (relaxed reference) and paper bending."""
    # Its edge springs are relaxed in the minimum the exact-subproblem Newton finds.
    lat, model, res = relaxed_flat(springfem.lattices.random(8, 8, seed=3), bending="paper",
                                   edge_springs=0.1, seed=1,
                                   relax_options={"subproblem": "exact"})
    return lat, model, res


def test_newton_converges_quadratically_from_flat(random_sheet):
    lat, _, _ = random_sheet
    model = springfem.Model(lat, bending="paper")
    # The exact subproblem (a factorisation per iteration) gives Newton's quadratic rate.
    res = springfem.relax(model, flat_start(lat, 1e-3, seed=5), subproblem="exact")
    assert res.converged and res.grad_norm <= 1e-10
    assert res.status == 0 and res.nfactor >= res.nit
    g = res.history["grad_norm"]
    g = g[np.r_[True, np.diff(g) != 0]]  # drop rejected steps (unchanged state)
    # Quadratic convergence: the ratios g_{k+1} / g_k fall fast, and the observed order
    # log(g_{k+1} / g_k) / log(g_k / g_{k-1}) of the last steps is well above 1 (2 in theory).
    lin = g[-2:] / g[-3:-1]
    assert lin[-1] < 1e-2 and lin[-1] < lin[-2]
    order = np.log(lin[-1]) / np.log(lin[-2])
    assert order > 1.5
    # The end is a minimum: the sheet buckled out of plane.
    assert np.ptp(res.x[:, 2]) > 1e-2


@pytest.mark.slow
def test_minimisers_agree_near_a_minimum(random_sheet):
    lat, model, ref = random_sheet
    x0 = ref.x + 1e-2 * np.random.default_rng(0).standard_normal(ref.x.shape)
    out = {}
    # Soft modes (curvature ~1e-4) turn a gradient g into a position error ~ g / 1e-4:
    # every method is driven to a gradient small enough for 1e-6 (L-BFGS-B stalls near 2e-9).
    for method, gtol in [("newton", 1e-12), ("flow", 1e-12), ("lbfgs", 1e-10), ("fire", 1e-10)]:
        res = springfem.relax(model, x0, method=method, gtol=gtol)
        assert res.grad_norm < 1e-8, (method, res.message)
        out[method] = res.x
    # L-BFGS-B stops once the energy no longer decreases in floating point, at a gradient of
    # 5e-10 to 5e-9 here: rms 3.7e-7 from Newton's minimum with CHOLMOD's reference, 1.04e-6
    # with scipy's (measured), so its bound is 3e-6; the others reach 1e-6.
    for method, tol in (("flow", 1e-6), ("lbfgs", 3e-6), ("fire", 1e-6)):
        _, _, rms = kabsch(out[method], out["newton"])
        assert rms < tol, method


@pytest.mark.parametrize("backend", BACKENDS)
def test_backends_agree(random_sheet, backend):
    lat, model, ref = random_sheet
    x0 = ref.x + 1e-2 * np.random.default_rng(1).standard_normal(ref.x.shape)
    res = springfem.relax(model, x0, backend=backend)
    base = springfem.relax(model, x0, backend="scipy")
    assert res.converged and res.backend == backend
    assert _aligned_distance(res.x, base.x) < 1e-8
    assert res.energy == pytest.approx(base.energy, rel=1e-10)


@pytest.mark.parametrize("build", [lambda: springfem.lattices.random(8, 8, seed=2),
                                   lambda: springfem.lattices.puckered(7, 7)])
def test_springs_only_sheets_reach_zero_energy(build):
    lat = build()
    res = springfem.relax(springfem.Model(lat), flat_start(lat, 1e-2, seed=0))
    assert res.converged
    assert res.energy < 1e-20
    assert np.ptp(res.x[:, 2]) > 1e-2  # frustration relieved out of plane


def test_equilateral_sheet_relaxes_flat():
    lat = springfem.lattices.equilateral(6, 6)
    res = springfem.relax(springfem.Model(lat, bending="paper"), flat_start(lat, 1e-2, seed=0))
    assert res.converged
    _, _, rms = kabsch(res.x, lat.points)
    assert rms < 1e-8


def test_constraints_hold_to_round_off(random_sheet):
    lat, model, ref = random_sheet
    line_dir = np.array([0.0, 0.0, 1.0])
    normal = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
    mid = lat.n_nodes // 2 + 4
    target = ref.x[mid] + np.array([0, 0, 0.5])
    c = springfem.Constraints(fixed=[0], lines={7: line_dir}, planes={63: normal},
                              prescribed={mid: target})
    x0 = ref.x
    res = springfem.relax(model, x0, constraints=c)
    assert res.converged
    np.testing.assert_array_equal(res.x[0], x0[0])
    np.testing.assert_array_equal(res.x[mid], target)
    d = res.x[7] - x0[7]
    assert np.linalg.norm(np.cross(d, line_dir)) < 1e-15 * max(1.0, np.linalg.norm(d))
    assert abs((res.x[63] - x0[63]) @ normal) < 1e-14
    assert np.linalg.norm(res.x[mid] - ref.x[mid]) > 0.4  # the load was carried


def test_maxiter_stop_is_not_converged(random_sheet):
    lat, model, _ = random_sheet
    res = springfem.relax(model, flat_start(lat, 1e-3, seed=5), maxiter=3)
    assert not res.converged and res.status == 1 and res.nit == 3
    assert "maximum" in res.message


def test_callback_stops_the_run(random_sheet):
    lat, model, _ = random_sheet
    seen = []
    res = springfem.relax(model, flat_start(lat, 1e-3, seed=5),
                          callback=lambda r: seen.append(r.energy) or len(seen) >= 2)
    assert res.status == 3 and not res.converged and len(seen) == 2


def test_bad_arguments_are_rejected(random_sheet):
    _, model, ref = random_sheet
    with pytest.raises(ValueError, match="method"):
        springfem.relax(model, ref.x, method="bfgs")
    with pytest.raises(ValueError, match="backend"):
        springfem.relax(model, ref.x, backend="mumps")
    with pytest.raises(ValueError, match="gtol"):
        springfem.relax(model, ref.x, gtol=-1)
    with pytest.raises(TypeError, match="unknown options"):
        springfem.relax(model, ref.x, trust=3)


def _explicit_flow(model, x0, t_end):
    """Fine explicit (RK45) integration of dx/dt = -grad E."""
    sol = solve_ivp(lambda t, y: -model.gradient(y), (0, t_end), x0.ravel(), method="RK45",
                    rtol=1e-9, atol=1e-12)
    return sol.y[:, -1].reshape(-1, 3)


@pytest.mark.slow
def test_flow_lands_where_the_explicit_flow_goes():
    # A small sheet with stiff bending so that the explicit flow settles in a short time; for
    # this start Newton with the exact subproblem ends in another minimum, so the case tells
    # the two apart.
    lat = springfem.lattices.with_edge_springs(springfem.lattices.random(5, 5, seed=3), 0.1)
    model = springfem.Model(lat, bending="paper", C=0.02)
    x0 = flat_start(lat, 0.05, seed=2)
    x_explicit = _explicit_flow(model, x0, 400.0)
    # The explicit flow takes the decisions (t <= 400); the slow creep along soft modes that
    # follows (to t ~ 3e4) is finished by a tightly controlled implicit flow.
    polished = springfem.relax(model, x_explicit, method="flow", tol=1e-5)
    for scheme in ("rodas4", "rodas3"):  # each at its default tol
        res = springfem.relax(model, x0, method="flow", scheme=scheme)
        assert res.converged
        assert kabsch(res.x, polished.x)[2] < 1e-6, scheme
    assert kabsch(springfem.relax(model, x0, subproblem="exact").x, polished.x)[2] > 1e-2


@pytest.mark.slow
@pytest.mark.parametrize("method,backend", [("newton", b) for b in BACKENDS]
                         + [("newton", "krylov"), ("flow", BACKENDS[-1]), ("flow", "krylov")])
def test_exactly_flat_frustrated_start_leaves_the_saddle(method, backend):
    # No noise: the gradient has no out-of-plane part, so the gradient test alone would pass
    # at the flat saddle; the result must be a minimum below it.
    lat = springfem.lattices.random(6, 6, seed=1)
    model = springfem.Model(lat, bending="paper")
    res = springfem.relax(model, lat.points, method=method, backend=backend)
    H = model.hessian(res.x).toarray()
    lowest = np.linalg.eigvalsh(H)[0]
    assert res.converged and res.status == 0
    assert lowest > -1e-10 * np.abs(np.diag(H)).max()
    assert res.energy < 0.5 * model.energy(lat.points)
    assert np.ptp(res.x[:, 2]) > 0.1 * lat.a  # it left the plane
