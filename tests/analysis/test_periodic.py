"""Periodic cells: builders, the periodic problem's derivatives, relaxation and bulk moduli."""

import json
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

import springfem
from springfem import lattices
from springfem.analysis import geometry
from springfem.analysis import periodic as P
from springfem.protocols import bulk_modulus as B
from springfem.solvers import linalg
from springfem.solvers.newton import DirectSubproblem, newton
from springfem.solvers.starts import flat_start

ROOT = Path(__file__).resolve().parents[2]
BACKENDS = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])
SQRT3 = np.sqrt(3.0)
K_EQUILATERAL = SQRT3 / 2  # docs/model.md, units of k
K_HONEYCOMB = SQRT3 / 6


def rel(a, b):
    return abs(a / b - 1)


@pytest.fixture(scope="module")
def moduli():
    """bulk_modulus of every builder, cached by (name, cells, max_strain, tension_only)."""
    builders = {"equilateral": P.equilateral_cell, "symmetric": P.puckered_symmetric_cell,
                "unrotated": lambda c: P.puckered_cell(c, rotate=False),
                "rotated": lambda c: P.puckered_cell(c, rotate=True)}
    cache = {}

    def get(name, cells=(1, 1), max_strain=3e-3, tension_only=True):
        key = (name, cells, max_strain, tension_only)
        if key not in cache:
            cache[key] = B.bulk_modulus(builders[name](cells), max_strain=max_strain,
                                        tension_only=tension_only)
        return cache[key]

    return get


# -- builders ------------------------------------------------------------------------------


@pytest.mark.parametrize("cells", [(1, 1), (2, 3), (3, 3)])
def test_builder_sizes_and_areas(cells):
    n = cells[0] * cells[1]
    for cell, per_cell, area in [(P.equilateral_cell(cells), 1, SQRT3 / 2),
                                 (P.puckered_cell(cells, rotate=False), 3, 3 * SQRT3 / 2),
                                 (P.puckered_cell(cells), 6, 3 * SQRT3)]:
        N = per_cell * n
        assert (cell.n_nodes, cell.n_springs, cell.n_hinges) == (N, 3 * N, 3 * N)
        assert len(cell.triangles) == 2 * N
        assert cell.area() == pytest.approx(n * area)
        # the reference cell is the flat lattice: every spring has length a
        assert np.allclose(cell.spring_lengths(), 1.0)


@pytest.mark.parametrize("rotate", [False, True])
def test_puckered_colouring_and_spokes(rotate):
    cell = P.puckered_cell((2, 2), rotate=rotate)
    colour, apex = cell.point_data["colour"], cell.point_data["apex"]
    assert np.all(colour[cell.springs[:, 0]] != colour[cell.springs[:, 1]])
    assert apex.sum() == cell.n_nodes // 3
    spokes = apex[cell.springs].any(axis=1)
    assert np.allclose(cell.rest_length[~spokes], 1.0)
    for i in np.flatnonzero(apex):
        mine = (cell.springs == i).any(axis=1)
        assert sorted(cell.rest_length[mine].round(6).tolist()) == [1.05] * 3 + [1.15] * 3


@pytest.mark.parametrize("rotate", [False, True])
def test_puckered_rest_lengths_are_those_of_the_finite_lattice(rotate):
    """Wrapping lattices.puckered onto the cell gives the cell's rest lengths (same rules)."""
    cell = P.puckered_cell((2, 2), rotate=rotate)
    lat = lattices.puckered(13, 14, rotate=rotate)
    box = cell.box[:, :2]
    # the finite lattice counts centre columns from its first one (x = 1.5 a, unswapped); the
    # cell from x = 0: shift by the axial site (-1, -1), which keeps the colours
    t = np.array([-1.5, -SQRT3 / 2])
    f = np.linalg.solve(box.T, (lat.points[:, :2] + t).T).T
    shift = np.floor(f + 1e-9).astype(int)
    home = lat.points[:, :2] + t - shift @ box
    node = np.argmin(np.linalg.norm(home[:, None] - cell.nodes[None, :, :2], axis=2), axis=1)
    assert np.allclose(home, cell.nodes[node, :2])
    table = {}
    for (a, b), s, length in zip(cell.springs, cell.spring_shifts, cell.rest_length):
        table[(a, b, *s)] = table[(b, a, *(-s))] = length
    checked = 0
    for (a, b), length in zip(lat.springs, lat.rest_length):
        if lat.point_data["apex"][[a, b]].any():  # springs of interior centres, and rims
            s = shift[b] - shift[a]
            assert table[(node[a], node[b], *s)] == pytest.approx(length)
            checked += 1
    assert checked > 100


def test_cell_validation():
    cell = P.equilateral_cell()
    with pytest.raises(ValueError, match="counter-clockwise"):
        P.PeriodicCell(cell.nodes, cell.box[::-1], cell.springs, cell.spring_shifts, 1.0, 1.0)
    with pytest.raises(ValueError, match="itself"):
        P.PeriodicCell(cell.nodes, cell.box, [[0, 0]], [[0, 0]], 1.0, 1.0)
    with pytest.raises(ValueError, match="in the plane"):
        P.PeriodicCell(cell.nodes, [[1, 0, 0.1], [0, 1, 0]], [[0, 0]], [[1, 0]], 1.0, 1.0)
    with pytest.raises(ValueError, match="hinge_shifts"):
        P.PeriodicCell(cell.nodes, cell.box, cell.springs, cell.spring_shifts, 1.0, 1.0,
                       hinges=cell.hinges)


# -- the periodic problem --------------------------------------------------------------------


def _random_problem(cell, box, pin, bending, seed=0):
    rng = np.random.default_rng(seed)
    x0 = cell.nodes + 0.08 * rng.standard_normal(cell.nodes.shape)
    box0 = cell.box.copy()
    box0[:, :2] += 0.08 * rng.standard_normal((2, 2))
    pr = P.PeriodicProblem(cell, x0, box0, box=box, pressure=0.37, pin=pin, bending=bending)
    return pr, 0.02 * rng.standard_normal(pr.n)


@pytest.mark.parametrize("build", [P.equilateral_cell, lambda c: P.puckered_cell(c),
                                   lambda c: P.puckered_cell(c, rotate=False)],
                         ids=["equilateral", "rotated", "unrotated"])
@pytest.mark.parametrize("cells", [(1, 1), (2, 1)])
@pytest.mark.parametrize("box,pin,bending", [("free", 0, None), ("free", None, "paper"),
                                             ("fixed", 0, "dihedral"), ("free", 2, "dihedral")])
def test_gradient_and_hessian_match_finite_differences(build, cells, box, pin, bending):
    cell = build(cells)
    pr, u = _random_problem(cell, box, pin if pin is None or pin < cell.n_nodes else 0, bending)
    E, g, H = pr.evaluate(u)
    if pr.n == 0:  # one pinned node in a fixed box: nothing left to move
        assert g.shape == (0,) and H.shape == (0, 0)
        return
    h = 1e-6
    eye = np.eye(pr.n)
    fd_g = np.array([(pr.evaluate(u + h * e, 0)[0] - pr.evaluate(u - h * e, 0)[0]) / (2 * h)
                     for e in eye])
    fd_H = np.array([(pr.evaluate(u + h * e, 1)[1] - pr.evaluate(u - h * e, 1)[1]) / (2 * h)
                     for e in eye])
    assert np.max(np.abs(g - fd_g)) <= 1e-7 * max(1.0, np.max(np.abs(g)))
    Hd = H.toarray()
    assert np.max(np.abs(Hd - fd_H)) <= 1e-6 * max(1.0, np.max(np.abs(Hd)))
    assert np.allclose(Hd, Hd.T, rtol=0, atol=1e-12 * np.max(np.abs(Hd)))
    if box == "free":  # the box unknowns really enter: derivatives w.r.t. them are non-zero
        assert np.max(np.abs(g[-3:])) > 1e-3 and np.max(np.abs(Hd[-3:, -3:])) > 1e-3


def test_pressure_term_is_P_times_area():
    cell = P.puckered_cell()
    pr, u = _random_problem(cell, "free", 0, None)
    E1 = pr.evaluate(u, 0)[0]
    pr.pressure = 0.0
    assert E1 - pr.evaluate(u, 0)[0] == pytest.approx(0.37 * pr.area(u), rel=1e-12)
    L = pr.box(u)
    assert pr.area(u) == pytest.approx(np.cross(L[0], L[1])[2], rel=1e-14)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("box", ["fixed", "free"])
def test_newton_relaxes_the_periodic_problem(backend, box):
    cell = P.puckered_cell((2, 2), rotate=False)
    x0 = P.ground_start(cell)
    pr = P.PeriodicProblem(cell, x0, box=box)
    res = newton(pr, np.zeros(pr.n), DirectSubproblem(linalg.make_factor(backend)))
    assert res.converged and res.grad_norm <= 1e-10
    assert np.array_equal(res.x[0], x0[0])  # the pinned node
    if box == "free":
        assert res.energy < 1e-18  # the puckered ground state has zero energy
        assert pr.area(res.u) < cell.area()  # the apexes popped: the sheet shrank in plane
    else:
        assert res.energy > 1e-4  # the flat box frustrates it


def test_unpinned_cell_relaxes_too():
    cell = P.puckered_cell()
    res = P.relax_cell(cell, "free", x0=P.ground_start(cell), pin=None)
    pinned = P.relax_cell(cell, "free", x0=P.ground_start(cell))
    assert res.converged and res.energy < 1e-18
    assert res.area == pytest.approx(pinned.area, rel=1e-9)


def test_backends_agree():
    if len(BACKENDS) < 2:
        pytest.skip("CHOLMOD is not installed")
    cell = P.puckered_cell((2, 1))
    a, b = (P.relax_cell(cell, "free", x0=P.ground_start(cell), backend=be) for be in BACKENDS)
    assert np.max(np.abs(a.x - b.x)) < 1e-8 and np.max(np.abs(a.box - b.box)) < 1e-8


# -- energies and moduli ---------------------------------------------------------------------


def test_equilateral_energy_is_zero_at_its_box_and_quadratic_in_strain():
    cell = P.equilateral_cell((2, 2))
    assert P.PeriodicProblem(cell).evaluate(np.zeros(3 * 3), 0)[0] < 1e-28
    E = {}
    for eps in (-2e-3, -1e-3, 1e-3, 2e-3):
        res = P.relax_cell(cell, "fixed", x0=cell.nodes * (1 + eps), box0=cell.box * (1 + eps))
        E[eps] = res.energy
    # every spring stretched by a eps: E = N * 3 * 1/2 k (a eps)^2 exactly (no relaxation)
    for eps, e in E.items():
        assert e == pytest.approx(1.5 * cell.n_nodes * eps**2, rel=1e-9)
    assert E[2e-3] / E[1e-3] == pytest.approx(4.0, rel=1e-9)


def test_equilateral_elastic_constants_are_lame_sqrt3_over_4():
    cell = P.equilateral_cell((2, 2))
    C = P.elastic_constants(cell)["C"]
    lam = mu = SQRT3 / 4  # central-force triangular lattice, lambda = mu = sqrt(3) k / 4
    assert np.allclose(C, [[lam + 2 * mu, lam, 0], [lam, lam + 2 * mu, 0], [0, 0, mu]],
                       atol=1e-10)


@pytest.mark.parametrize("name,exact", [("equilateral", K_EQUILATERAL),
                                        ("symmetric", K_HONEYCOMB)])
def test_exact_bulk_moduli_by_both_routes(moduli, name, exact):
    out = moduli(name)
    assert out["converged"]
    assert rel(out["K_strain"], exact) < 1e-3
    assert rel(out["K_pressure"], exact) < 1e-3
    assert rel(out["K_strain_linear"], exact) < 1e-9 and rel(out["K_pressure_linear"], exact) < 1e-9
    assert out["ground_energy"] < 1e-18


def test_routes_agree_for_the_unrotated_asymmetric_cell(moduli):
    out = moduli("unrotated")
    assert rel(out["K_strain"], out["K_pressure"]) < 1e-4
    assert rel(out["K_strain"], out["K_strain_linear"]) < 1e-4
    assert out["ground_energy"] < 1e-18
    C = np.array(out["elastic_constants"])  # 3-fold symmetric: isotropic
    assert C[0, 0] == pytest.approx(C[1, 1], rel=1e-8)
    assert C[2, 2] == pytest.approx((C[0, 0] - C[0, 1]) / 2, rel=1e-8)


def test_rotated_cell_routes_measure_its_anisotropy(moduli):
    """The swapped columns make the rotated cell orthotropic (C11 != C22): isotropic strain
    (K_strain = (C11 + C22 + 2 C12) / 4) and pressure (K = 1 / (S11 + S22 + 2 S12)) then
    measure different moduli; each route matches its linear-response value."""
    out = moduli("rotated")
    assert rel(out["K_strain"], out["K_strain_linear"]) < 1e-4
    assert rel(out["K_pressure"], out["K_pressure_linear"]) < 1e-3
    C = np.array(out["elastic_constants"])
    assert C[1, 1] > 4 * C[0, 0]  # stiff along the columns, soft across them
    assert out["K_strain"] / out["K_pressure"] > 2.0


@pytest.mark.parametrize("name,sizes,max_strain,tension_only", [
    ("equilateral", [(2, 2), (3, 3)], 3e-3, False),
    ("symmetric", [(2, 2), (3, 3)], 3e-3, False),
    ("unrotated", [(2, 2), (3, 3), (2, 1)], 1e-3, False),
    ("rotated", [(2, 2), (2, 1), (1, 2)], 1e-3, False),
    # cells that buckle under 0.3 % compression (unrotated 2 x 2 and 3 x 3; rotated 3 x 3
    # under any compression): stretched states only
    ("unrotated", [(2, 2), (3, 3)], 3e-3, True),
    ("rotated", [(3, 3)], 3e-3, True),
])
def test_bulk_modulus_does_not_depend_on_the_cells_per_side(moduli, name, sizes, max_strain,
                                                            tension_only):
    one = moduli(name, (1, 1), max_strain, tension_only)
    for cells in sizes:
        out = moduli(name, cells, max_strain, tension_only)
        assert out["converged"] and out["fit_residual"] < 1e-3
        assert out["area_per_cell"] == pytest.approx(one["area_per_cell"], rel=1e-9)
        for key in ("K_strain", "K_pressure"):
            assert rel(out[key], one[key]) < 1e-6, (cells, key)
            assert rel(out[key], out[key + "_linear"]) < 1e-4, (cells, key)


def test_supercell_buckling_under_compression_halves_the_range():
    """Beyond about 0.2 % compression the unrotated 2 x 2 cell buckles (a zone-boundary soft
    mode; the 1 x 1 cell cannot show it). Symmetric strains of 0.3 % then give a fit that is
    not quadratic; halving the range once recovers the linear response (the Hessian's own
    value, an independent route), and says so."""
    cell = P.puckered_cell((2, 2), rotate=False)
    with pytest.warns(P.PeriodicWarning, match="not quadratic"):
        kept = B.bulk_modulus(cell, route="strain", tension_only=False, halvings=0)
    assert kept["fit_residual"] > 1e-2 and kept["max_strain_used"] == 3e-3
    assert kept["K_strain"] < 0.8 * kept["K_strain_linear"]
    with pytest.warns(P.PeriodicWarning, match="halving the range to 0.0015"):
        halved = B.bulk_modulus(cell, route="strain", tension_only=False)
    assert halved["max_strain_used"] == 1.5e-3 and len(halved["strain_ranges"]) == 2
    assert halved["strain_ranges"][0] == [3e-3, kept["fit_residual"]]
    assert halved["fit_residual"] < 1e-3
    assert rel(halved["K_strain"], kept["K_strain_linear"]) < 1e-4
    # the default, stretching only as the study does: no buckling, no halving
    with warnings.catch_warnings():
        warnings.simplefilter("error", P.PeriodicWarning)
        stretched = B.bulk_modulus(cell, route="strain")
    assert stretched["max_strain_used"] == 3e-3 and len(stretched["strain_ranges"]) == 1
    assert rel(stretched["K_strain"], kept["K_strain_linear"]) < 1e-5
    assert min(stretched["strain_areas"]) == pytest.approx(stretched["area"], rel=1e-12)


def test_halving_is_bounded(monkeypatch):
    # a fit that is never smooth: the range is halved `halvings` times, then a warning
    fit = B._fit
    monkeypatch.setattr(B, "_fit", lambda t, y, degree=2: (fit(t, y, degree)[0], 0.5))
    with pytest.warns(P.PeriodicWarning) as record:
        out = B.bulk_modulus(P.equilateral_cell(), route="both", halvings=2)
    assert [r[0] for r in out["strain_ranges"]] == [3e-3, 1.5e-3, 7.5e-4]
    assert out["max_strain_used"] == 7.5e-4 and out["fit_residual"] == 0.5
    assert sum("halving" in str(w.message) for w in record) == 2
    assert sum("not quadratic" in str(w.message) for w in record) == 1
    # the strain range sampled at the last try: stretches up to 0.075 %
    assert max(out["strain_areas"]) / out["area"] == pytest.approx(1.00075**2, rel=1e-12)
    with pytest.raises(ValueError, match="halvings"):
        B.bulk_modulus(P.equilateral_cell(), halvings=-1)


def test_supercell_ground_state_is_the_tiled_primitive_state():
    cell = P.puckered_cell((3, 2))
    g = P.find_ground_state(cell)
    first = g.primitive_result
    x, box = cell.tile(first.x, first.box)
    assert g.converged and np.allclose(g.x, x, atol=1e-9) and np.allclose(g.box, box, atol=1e-9)
    assert g.area == pytest.approx(6 * first.area, rel=1e-12)


# -- the finite sheet ------------------------------------------------------------------------


def _finite_apex_heights(lat, x, margin):
    pts, s = lat.points, lat.springs
    lo, hi = pts[:, :2].min(axis=0) + margin, pts[:, :2].max(axis=0) - margin
    out = []
    for i in np.flatnonzero(lat.point_data["apex"]):
        if np.all((pts[i, :2] >= lo) & (pts[i, :2] <= hi)):
            nb = np.r_[s[s[:, 0] == i, 1], s[s[:, 1] == i, 0]]
            c, n, _ = geometry.fit_midplane(x[nb])
            out.append((x[i] - c) @ n)
    return np.abs(out)


@pytest.mark.parametrize("rotate", [True, False])
def test_apex_height_of_periodic_and_large_finite_sheets_agree(rotate):
    cell = P.puckered_cell(rotate=rotate)
    g = P.find_ground_state(cell)
    _, periodic = P.apex_heights(cell, g.x, g.box)
    lat = lattices.puckered(24, 24, rotate=rotate)
    x0 = flat_start(lat, 1e-3, seed=0)
    x0[lat.point_data["apex"], 2] += 0.02  # all apexes to one side, as in the periodic cell
    res = springfem.relax(springfem.Model(lat), x0)
    finite = _finite_apex_heights(lat, res.x, margin=3.0)
    assert res.converged and len(finite) > 50
    assert np.all(periodic > 0.3)
    assert rel(finite.mean(), np.abs(periodic).mean()) < 0.02
    assert rel(np.median(finite), np.abs(periodic).mean()) < 0.02


# -- the scene entry point -------------------------------------------------------------------


def _run_scene(scene):
    """The bulk-modulus protocol of a scene's tables (``[protocol] type`` filled in)."""
    from springfem.scene import load_scene

    protocol = {"type": "bulk-modulus", **scene.get("protocol", {})}
    return B.run_bulk_modulus_scene(load_scene({**scene, "protocol": protocol}))


def test_run_bulk_modulus_scene_returns_json():
    out = _run_scene({
        "lattice": {"type": "puckered", "periodic": True, "cells": [2, 2], "rotate": False,
                    "a_m": 1.1, "a_l": 1.1},
        "energy": {"k": 2.0},
        "protocol": {"type": "bulk-modulus", "route": "both", "max_strain": 3e-3}})
    json.dumps(out)
    assert rel(out["K_strain"], 2 * K_HONEYCOMB) < 1e-3
    assert rel(out["K_pressure"], 2 * K_HONEYCOMB) < 1e-3
    assert (out["n_nodes"], out["n_springs"], out["cells"]) == (12, 36, [2, 2])
    assert out["area_per_cell"] == pytest.approx(3 * SQRT3 / 2, rel=1e-9)
    assert out["ground_energy"] < 1e-18
    assert (out["max_strain_used"], out["tension_only"]) == (3e-3, True)
    only = _run_scene({"lattice": {"type": "equilateral", "periodic": True},
                       "protocol": {"route": "pressure"}})
    assert only["K_strain"] is None and rel(only["K_pressure"], K_EQUILATERAL) < 1e-3
    with pytest.raises(ValueError, match="periodic"):
        _run_scene({"lattice": {"type": "equilateral"}})
    with pytest.raises(ValueError, match="type"):
        _run_scene({"lattice": {"type": "random", "periodic": True}})


def test_scene_strain_keys_reach_bulk_modulus(monkeypatch):
    seen = []
    real = B.bulk_modulus
    monkeypatch.setattr(B, "bulk_modulus", lambda *a, **kw: seen.append(kw) or real(*a, **kw))
    base = {"lattice": {"type": "equilateral", "periodic": True}}
    out = _run_scene({**base, "protocol": {"tension_only": False,
                                           "max_strain": 2e-3, "n_points": 3}})
    assert seen[-1]["tension_only"] is False and seen[-1]["max_strain"] == 2e-3
    assert seen[-1]["n_points"] == 3 and out["tension_only"] is False
    assert out["strain_ranges"][0][0] == 2e-3
    _run_scene(base)
    assert seen[-1]["tension_only"] is True and seen[-1]["max_strain"] == 3e-3


EXAMPLES = sorted((ROOT / "examples").glob("bulk-modulus-*.toml"))


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.name)
def test_bulk_modulus_examples_run(path):
    scene = tomllib.loads(path.read_text())
    assert scene["protocol"]["type"] == "bulk-modulus" and scene["lattice"]["periodic"]
    out = _run_scene(scene)
    assert out["converged"] and out["fit_residual"] < 1e-2
    assert out["K_strain"] > 0 and out["K_pressure"] > 0


def test_there_are_bulk_modulus_examples():
    assert len(EXAMPLES) >= 3


def test_scene_n_points_minimum_follows_tension_only():
    from springfem.scene import SceneError, load_scene

    lattice = {"type": "equilateral", "periodic": True}
    with pytest.raises(SceneError, match=r"^\[protocol\] n_points: expected an integer >= 4"):
        load_scene({"lattice": lattice, "protocol": {"type": "bulk-modulus", "n_points": 3}})
    p = load_scene({"lattice": lattice, "protocol": {"type": "bulk-modulus", "n_points": 3,
                                                      "tension_only": False}})["protocol"]
    assert (p["n_points"], p["tension_only"]) == (3, False)
    assert load_scene({"lattice": lattice,
                       "protocol": {"type": "bulk-modulus"}})["protocol"]["tension_only"]


@pytest.mark.parametrize("backend", BACKENDS)
def test_relax_takes_a_prebuilt_periodic_problem(backend):
    """relax on a PeriodicProblem runs the same Newton as the explicit wiring and relax_cell."""
    cell = P.puckered_cell((2, 1))
    x0 = P.ground_start(cell)
    by_cell = P.relax_cell(cell, "free", x0=x0, backend=backend)
    pr = P.PeriodicProblem(cell, x0, box="free")
    by_relax = springfem.relax(pr, backend=backend, subproblem="exact", gtol_abs=1e-10,
                               escape_saddles=False)
    pr2 = P.PeriodicProblem(cell, x0, box="free")
    wired = newton(pr2, np.zeros(pr2.n), DirectSubproblem(linalg.make_factor(backend)),
                   gtol_abs=1e-10, maxiter=1000, escape_saddles=False)
    assert by_cell.converged and by_cell.nit > 2
    for res in (by_relax, wired):
        assert res.nit == by_cell.nit and res.nfactor == by_cell.nfactor
        assert np.array_equal(res.x, by_cell.x) and np.array_equal(res.u, by_cell.u)
    # a relative gtol is in units of the problem's k a
    small = P.puckered_cell(k=4.0, a=0.5)
    stiff = P.PeriodicProblem(small, P.ground_start(small), box="free")
    assert stiff.force_unit == pytest.approx(2.0, rel=1e-15)
    res = springfem.relax(stiff, backend=backend, gtol=1e-9)
    assert res.converged and res.grad_norm <= 1e-9 * 2.0
    with pytest.raises(ValueError, match="prebuilt problem"):
        springfem.relax(pr, x0=x0)
