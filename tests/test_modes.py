"""Floppy modes: rigid motions, zero-mode counts, Maxwell-Calladine, floppiness, the scene."""

import json
from functools import lru_cache
from pathlib import Path

import meshio
import numpy as np
import pytest
import scipy.linalg as la
import scipy.sparse as sp

import springfem
from springfem import lattices
from springfem.analysis.modes import (
    compatibility_matrix,
    floppiness_by_class,
    floppy_modes,
    lowest_modes,
    rigid_modes,
    self_stress_count,
)
from springfem.commands.cli import main
from springfem.scene import SceneError, load_scene, run_scene
from springfem.solvers import linalg
from springfem.solvers.starts import flat_start

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = ["scipy"] + (["cholmod"] if linalg.have_cholmod() else [])
CORNERS_7 = [0, 6, 42, 48]  # nodes (0, 0), (6, 0), (0, 6), (6, 6) of a 7 x 7 sheet


def maxwell(lat, n_self_stress):
    """Maxwell-Calladine: floppy modes = 3N - S - 6 + states of self-stress."""
    return 3 * lat.n_nodes - lat.n_springs - 6 + n_self_stress


@lru_cache
def relaxed(kind, rows, noise, seed=0):
    """A free springs-only sheet relaxed from flat + noise to gtol 1e-12: (lattice, x)."""
    lat = (lattices.random(rows, rows, seed=1) if kind == "random"
           else lattices.puckered(rows, rows))
    res = springfem.relax(springfem.Model(lat), flat_start(lat, noise, seed), gtol=1e-12)
    assert res.converged, res.message
    return lat, res.x


def null_space_floppiness(lat, x):
    """Reference floppiness at a stress-free state: null(C) (dense SVD) minus rigid motions."""
    N = la.null_space(compatibility_matrix(lat, x).toarray(), rcond=1e-6)
    R = rigid_modes(x)
    U, s, _ = np.linalg.svd(N - R @ (R.T @ N), full_matrices=False)
    Q = U[:, s > 0.5]
    return Q.shape[1], np.linalg.norm(Q.reshape(lat.n_nodes, 3, -1), axis=2)


# -- rigid motions ---------------------------------------------------------------------


def test_rigid_modes_are_orthonormal_rigid_motions():
    x = np.random.default_rng(0).standard_normal((30, 3)) * [3.0, 1.0, 0.2]
    R = rigid_modes(x)
    assert R.shape == (90, 6)
    np.testing.assert_allclose(R.T @ R, np.eye(6), atol=1e-13)
    # first order rigid: every pairwise distance changes by O(eps^2) only
    i, j = np.triu_indices(len(x), 1)
    d0 = np.linalg.norm(x[i] - x[j], axis=1)
    for col in R.T:
        y = x + 1e-6 * col.reshape(-1, 3)
        assert np.max(np.abs(np.linalg.norm(y[i] - y[j], axis=1) - d0)) < 1e-11
    # the span is that of the six textbook motions (translations, e_k x (x - centroid))
    c = x - x.mean(axis=0)
    B = np.concatenate([np.tile(np.eye(3), (len(x), 1)),
                        np.stack([np.cross(e, c).ravel() for e in np.eye(3)], axis=1)], axis=1)
    np.testing.assert_allclose(la.svdvals(R.T @ la.orth(B)), 1.0, atol=1e-12)


def test_rigid_modes_are_exact_zero_modes_of_free_sheets():
    flat = lattices.equilateral(6, 6)
    lat, x = relaxed("random", 6, 1e-2)
    # at an equilibrium (g = 0) translations and rotations are exact zero modes of H
    for model, y in ((springfem.Model(flat), flat.points), (springfem.Model(lat), x),
                     (springfem.Model(flat, bending="paper"), flat.points)):
        H = model.hessian(y)
        assert np.max(np.abs(H @ rigid_modes(y))) < 1e-12 * abs(H).max()


# -- counts ----------------------------------------------------------------------------


@pytest.mark.parametrize("dense_max", [3000, 0], ids=["dense", "sparse"])
def test_free_flat_equilateral_sheet_zero_modes(dense_max):
    # Flat and unstressed, each bar's Hessian block is k u u^T with u in the plane: the
    # z rows and columns of H vanish, so all N out-of-plane displacements are zero modes.
    # In the plane the triangulated patch is rigid (2-D Maxwell count 2N - 3 = rank), which
    # leaves its 3 in-plane rigid motions (x, y translations, rotation about z).
    # n_zero = N + 3; 6 of them are rigid (the z translation and the two tilts are z modes),
    # so n_floppy = N - 3.
    lat = lattices.equilateral(8, 8)
    N = lat.n_nodes
    model = springfem.Model(lat)
    H = model.hessian(lat.points).toarray()
    assert np.max(np.abs(H[2::3])) < 1e-15 * np.max(np.abs(H))  # zero up to 1 - l / |x_ab|
    r = floppy_modes(model, lat.points, dense_max=dense_max)
    assert r.method == ("dense" if dense_max else "sparse")
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (N + 3, 6, N - 3) == (67, 6, 61)
    assert r.gap > 1e10 and r.threshold == pytest.approx(1e-8 * r.lambda_max)
    assert np.all(r.eigenvalues[:r.n_zero] <= r.threshold) and r.eigenvalues[r.n_zero] > 1e-3
    # floppy modes are the z displacements orthogonal to the 3 z-rigid motions
    np.testing.assert_allclose(r.modes.T @ r.modes, np.eye(N - 3), atol=1e-10)
    assert np.max(np.abs(r.floppiness[:, :2])) < 1e-6
    Rz = rigid_modes(lat.points)[2::3]
    np.testing.assert_allclose(r.floppiness[:, 2], np.sqrt(1 - np.sum(Rz**2, axis=1)),
                               atol=1e-8)
    # Maxwell-Calladine holds here too, with the S - (2N - 3) in-plane self-stresses
    n_ss = self_stress_count(lat, lat.points)
    assert n_ss == lat.n_springs - (2 * N - 3) == 36
    assert r.n_floppy == maxwell(lat, n_ss)


def test_relaxed_random_sheet_obeys_maxwell_and_edge_springs_remove_modes():
    lat, x = relaxed("random", 6, 1e-2)
    model = springfem.Model(lat)
    assert model.energy(x) < 1e-20 and np.ptp(x[:, 2]) > 0.1  # stress-free and non-planar
    r = floppy_modes(model, x)
    n_ss = self_stress_count(lat, x)
    # generic: no self-stress, 3N - S - 6 = 108 - 85 - 6 = 17 floppy modes
    assert n_ss == 0
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (23, 6, 17) == (maxwell(lat, 0) + 6, 6, 17)
    assert r.gap > 1e6
    # the same count from the compatibility matrix alone (dense null space)
    assert null_space_floppiness(lat, x)[0] == 17
    # edge springs at their lengths in x: still stress-free, more constraints
    edge = lattices.with_edge_springs(lat, reference=x)
    model_e = springfem.Model(edge)
    assert model_e.energy(x) < 1e-20
    r_e = floppy_modes(model_e, x)
    n_ss_e = self_stress_count(edge, x)
    assert r_e.n_floppy < r.n_floppy and r_e.n_rigid == 6
    assert r_e.n_floppy == maxwell(edge, n_ss_e)
    # the extra springs remove all 17 floppy (edge) modes; the others are redundant
    extra = edge.n_springs - lat.n_springs
    assert (r_e.n_floppy, n_ss_e) == (0, extra - r.n_floppy)
    assert not np.any(r_e.floppiness)


def test_self_stress_sparse_path_matches_dense():
    lat, x = relaxed("random", 6, 1e-2)
    edge = lattices.with_edge_springs(lat, reference=x)
    for sheet, y in ((lat, x), (edge, x), (lat, lat.points)):
        assert self_stress_count(sheet, y, dense_max=0) == self_stress_count(sheet, y)


# -- floppiness ------------------------------------------------------------------------


def test_floppiness_lies_in_unit_interval_and_is_largest_on_the_perimeter():
    lat, x = relaxed("random", 7, 1e-2)
    r = floppy_modes(springfem.Model(lat), x)
    F = r.floppiness
    assert F.shape == (lat.n_nodes, 3) and r.n_floppy == 21
    assert np.all((F >= 0) & (F <= 1))
    assert np.sum(F**2) == pytest.approx(r.n_floppy, rel=1e-10)  # trace of the projector
    n, F_ref = null_space_floppiness(lat, x)
    assert n == r.n_floppy
    np.testing.assert_allclose(F, F_ref, atol=1e-8)
    perimeter = lat.boundary_nodes()
    assert F[perimeter].mean() > 2 * F[~perimeter].mean()


def test_vertical_corner_displacements_of_a_puckered_sheet_are_almost_floppy():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    assert r.n_floppy == maxwell(lat, self_stress_count(lat, x)) == 21
    n, F_ref = null_space_floppiness(lat, x)
    np.testing.assert_allclose(r.floppiness, F_ref, atol=1e-8)
    # Where on the zero-energy manifold the sheet lands depends on the relaxation's path;
    # what holds everywhere (start seeds 0-5): the two-spring corners (0 and 42) move almost
    # only floppily (F_z > 0.9), the three-spring ones less (0.67-0.93), and every corner more
    # than the interior nodes on average (about 0.4).
    Fz = r.floppiness[CORNERS_7, 2]
    assert np.all(Fz[[0, 2]] > 0.9), Fz
    assert np.all(Fz > r.floppiness[~lat.boundary_nodes(), 2].mean()), Fz
    # A corner with two springs moves normal to their plane as a one-node mechanism q; its
    # floppy part (q minus the rigid motions) gives the lower bound F_z >= |q_f . e_z| / |q_f|.
    R = rigid_modes(x)
    for c in (0, 42):
        ends = lat.springs[(lat.springs == c).any(axis=1)].ravel()
        p, q_ = ends[ends != c]  # exactly two springs
        normal = np.cross(x[p] - x[c], x[q_] - x[c])
        q = np.zeros(3 * lat.n_nodes)
        q[3 * c:3 * c + 3] = normal / np.linalg.norm(normal)
        qf = q - R @ (R.T @ q)
        assert r.floppiness[c, 2] >= abs(qf[3 * c + 2]) / np.linalg.norm(qf) - 1e-12


def rigid_projector_diagonal(x):
    """diag of the projector onto the 6 rigid motions, in closed form: (N, 3).

    Translations give 1/N per coordinate. Rotations about the centroid, u_j = w x c_j =
    A_j w with A_j = -[c_j]_x, are orthogonal to them and have the Gram matrix
    sum A_j^T A_j = I (the inertia tensor sum |c|^2 1 - c c^T), so their projector's
    block at node j is A_j I^-1 A_j^T.
    """
    c = x - x.mean(axis=0)
    inertia = np.sum(c * c) * np.eye(3) - c.T @ c
    cross = np.zeros((len(c), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2], cross[:, 1, 2] = -c[:, 2], c[:, 1], -c[:, 0]
    cross -= np.transpose(cross, (0, 2, 1))  # [c]_x
    blocks = cross @ np.linalg.inv(inertia) @ np.transpose(cross, (0, 2, 1))
    return 1.0 / len(c) + np.diagonal(blocks, axis1=1, axis2=2)


def test_null_space_reading_adds_the_rigid_motions():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    assert r.n_rigid == 6
    assert np.all(r.floppiness_null >= r.floppiness - 1e-12)
    # the zero-mode space is the floppy subspace plus the six rigid motions, orthogonally
    np.testing.assert_allclose(r.floppiness_null**2 - r.floppiness**2,
                               rigid_projector_diagonal(x), atol=1e-9)
    assert np.sum(r.floppiness_null**2) == pytest.approx(r.n_zero, rel=1e-10)
    assert r.reading("include") is r.floppiness_null and r.reading() is r.floppiness
    with pytest.raises(ValueError, match="rigid"):
        r.reading("keep")


def test_rigid_only_null_space_gives_the_rigid_projector():
    # edge springs at their lengths in x remove every floppy mode of the random sheet: the
    # null space is the six rigid motions, and the included reading is their projector
    lat, x = relaxed("random", 6, 1e-2)
    edge = lattices.with_edge_springs(lat, reference=x)
    r = floppy_modes(springfem.Model(edge), x)
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (6, 6, 0)
    assert not np.any(r.floppiness)
    np.testing.assert_allclose(r.floppiness_null, np.sqrt(rigid_projector_diagonal(x)),
                               atol=1e-9)


def test_floppiness_by_class_of_a_puckered_sheet():
    lat, x = relaxed("puckered", 7, 1e-3)
    r = floppy_modes(springfem.Model(lat), x)
    s = floppiness_by_class(r.floppiness, lat)
    counts = {k: v["nodes"] for k, v in s["classes"].items()}
    assert counts == {"acute_corner": 2, "obtuse_corner": 2, "boundary": 20, "interior": 25}
    assert [c["node"] for c in s["corners"]] == CORNERS_7
    assert [c["class"] for c in s["corners"]] == ["acute_corner", "obtuse_corner",
                                                   "acute_corner", "obtuse_corner"]
    assert [(c["col"], c["row"]) for c in s["corners"]] == [(0, 0), (6, 0), (0, 6), (6, 6)]
    np.testing.assert_allclose([c["F"] for c in s["corners"]], r.floppiness[CORNERS_7])
    interior = ~lat.boundary_nodes()
    np.testing.assert_allclose(s["classes"]["interior"]["F"],
                               r.floppiness[interior].mean(axis=0))
    side = lat.boundary_nodes()
    side[CORNERS_7] = False
    np.testing.assert_allclose(s["classes"]["boundary"]["F"], r.floppiness[side].mean(axis=0))


# -- eigen-solvers ---------------------------------------------------------------------


@lru_cache
def plate_20():
    """A flat 20 x 20 plate with paper hinges: its Hessian and its dense lowest 10 pairs."""
    lat = lattices.equilateral(20, 20)
    H = springfem.Model(lat, bending="paper").hessian(lat.points)
    return H, lowest_modes(H, k=10)


@pytest.mark.parametrize("backend", BACKENDS)
def test_dense_and_sparse_shift_invert_agree_on_a_20_by_20_sheet(backend):
    # 6 rigid zero modes, then distinct bending modes (~1e-7 k: C = k a^2 / 3000)
    H, (w_d, V_d) = plate_20()
    w_s, V_s = lowest_modes(H, k=10, dense_max=0, backend=backend)
    assert w_d[6] > 1e-8 and np.all(np.diff(w_d[6:]) > 1e-3 * w_d[6])
    np.testing.assert_allclose(w_s, w_d, rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(la.svdvals(V_d[:, :6].T @ V_s[:, :6]), 1.0, atol=1e-8)
    np.testing.assert_allclose(np.abs(np.sum(V_d[:, 6:] * V_s[:, 6:], axis=0)), 1.0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_sparse_path_shifts_past_negative_eigenvalues(backend):
    # H - 0.05 I: indefinite, so the first shifts fail to factorise and s grows to ~0.1;
    # the 23 zero modes of H become a cluster at -0.05 that is hardly separated from the
    # rest in (H + s I)^-1, where plain Lanczos has missed copies of it (the deflation
    # step of lowest_modes must find them)
    lat, x = relaxed("random", 6, 1e-2)
    H = springfem.Model(lat).hessian(x) - 0.05 * sp.identity(3 * lat.n_nodes, format="csr")
    w_d, _ = lowest_modes(H, k=30)
    assert w_d[0] < 0
    w_s, V_s = lowest_modes(H, k=30, dense_max=0, backend=backend)
    np.testing.assert_allclose(w_s, w_d, atol=1e-12)
    np.testing.assert_allclose(V_s.T @ V_s, np.eye(30), atol=1e-10)
    # all below -0.049: the 23 zero modes of H (its first non-zero eigenvalue is ~3e-3)
    w_t, _ = lowest_modes(H, tol=-0.049, n_above=2, dense_max=0, backend=backend)
    np.testing.assert_allclose(w_t, w_d[:len(w_t)], atol=1e-12)
    assert np.sum(w_t <= -0.049) == len(w_t) - 2 == 23


@pytest.mark.parametrize("backend", BACKENDS)
def test_sparse_path_finds_every_copy_of_a_repeated_eigenvalue(backend):
    # 30 identical blocks: each eigenvalue 30-fold, exactly. Indefinite, so the shift grows
    # to ~0.1 and the -0.05 cluster is barely separated from -0.048 in (H + s I)^-1: plain
    # Lanczos then returns only 13-22 of its 30 copies; the deflated searches must add them.
    rng = np.random.default_rng(0)
    U = la.qr(rng.standard_normal((5, 5)))[0]
    block = sp.csr_matrix(U @ np.diag([-0.05, -0.048, -0.04, 1.0, 2.0]) @ U.T)
    H = sp.kron(sp.identity(30), block).tocsr()
    w, V = lowest_modes(H, tol=-0.049, n_above=1, dense_max=0, backend=backend)
    np.testing.assert_allclose(w, [-0.05] * 30 + [-0.048], atol=1e-8)
    np.testing.assert_allclose(V.T @ V, np.eye(31), atol=1e-10)
    assert np.max(np.abs(H @ V - V * w)) < 1e-6
    w, V = lowest_modes(H, k=40, dense_max=0, backend=backend)
    np.testing.assert_allclose(w, [-0.05] * 30 + [-0.048] * 10, atol=1e-8)


def test_a_frustrated_flat_start_is_a_saddle():
    # rest lengths 1 +- 5 %: the flat sheet is stressed, and compressed springs buckle out of
    # plane (negative eigenvalues); zero modes are |lambda| <= threshold, never the negative ones
    lat = lattices.random(5, 5, seed=1)
    r = floppy_modes(springfem.Model(lat), flat_start(lat, 0.0))
    assert r.n_negative > 0 and np.all(r.eigenvalues[:r.n_negative] < -r.threshold)
    zero = r.eigenvalues[r.n_negative:r.n_negative + r.n_zero]
    assert np.all(np.abs(zero) <= r.threshold)
    # not an equilibrium (in-plane forces): only the 3 translations stay zero modes, since
    # H (w x x) = -(w x g) terms make rotations zero modes only where the gradient vanishes
    assert (r.n_zero, r.n_rigid, r.n_floppy) == (3, 3, 0)
    lat, x = relaxed("random", 6, 1e-2)
    assert floppy_modes(springfem.Model(lat), x).n_negative == 0


def test_lowest_modes_checks_its_arguments():
    H = sp.identity(5, format="csr")
    for kw in ({}, {"k": 2, "tol": 0.1}, {"k": 0}, {"k": 6}, {"tol": 0.1, "n_above": -1}):
        with pytest.raises(ValueError):
            lowest_modes(H, **kw)
    with pytest.raises(ValueError, match="rel_tol"):
        floppy_modes(springfem.Model(lattices.equilateral(3, 3)), np.zeros((9, 3)), rel_tol=2)


# -- the modes protocol ----------------------------------------------------------------

MODES_KEYS = {"n_zero", "n_rigid", "n_floppy", "n_self_stress", "gap", "n_nodes", "n_springs",
              "energy", "grad_norm", "converged", "threshold", "lambda_max", "maxwell_floppy"}


def test_modes_protocol_json_and_vtu(tmp_path):
    scene = {"lattice": {"type": "random", "rows": 6, "cols": 6, "seed": 1},
             "start": {"noise": 1e-2}, "solver": {"gtol": 1e-12},
             "protocol": {"type": "modes", "write_modes": True, "max_modes": 3},
             "output": {"vtu": "m.vtu"}}
    result = run_scene(scene, out_dir=tmp_path)
    assert MODES_KEYS <= set(result) and result["protocol"] == "modes"
    assert json.loads(json.dumps(result)) == result  # JSON-able as it is
    assert result["converged"] and result["relaxed"] and result["nit"] > 0
    assert (result["n_zero"], result["n_rigid"], result["n_floppy"], result["n_self_stress"],
            result["maxwell_floppy"]) == (23, 6, 17, 0, 17)
    mesh = meshio.read(result["files"]["vtu"])
    assert {"floppiness", "floppiness_floppy", "floppiness_null", "mode_0", "mode_1",
            "mode_2"} <= set(mesh.point_data)
    assert "mode_3" not in mesh.point_data
    lat = lattices.random(6, 6, seed=1)
    r = floppy_modes(springfem.Model(lat), mesh.points)
    np.testing.assert_allclose(mesh.point_data["floppiness"], r.floppiness, atol=1e-6)
    modes = np.stack([mesh.point_data[f"mode_{j}"].ravel() for j in range(3)], axis=1)
    np.testing.assert_allclose(modes.T @ modes, np.eye(3), atol=1e-6)
    assert np.linalg.norm(modes - r.modes @ (r.modes.T @ modes)) < 1e-6  # in the subspace


def test_modes_protocol_rigid_key_picks_the_reading(tmp_path):
    base = {"lattice": {"type": "puckered", "rows": 5, "cols": 5}, "start": {"noise": 1e-3},
            "solver": {"gtol": 1e-12, "method": "newton"}, "output": {"vtu": "m.vtu"}}
    got = {}
    for rigid in ("remove", "include"):
        scene = {**base, "protocol": {"type": "modes", "rigid": rigid}}
        result = run_scene(scene, out_dir=tmp_path / rigid)
        mesh = meshio.read(result["files"]["vtu"])
        F, F_f, F_n = (mesh.point_data[k] for k in ("floppiness", "floppiness_floppy",
                                                    "floppiness_null"))
        assert result["rigid"] == rigid
        np.testing.assert_array_equal(F, F_f if rigid == "remove" else F_n)
        assert np.all(F_n >= F_f - 1e-9) and np.max(F_n - F_f) > 0.01
        interior = result["floppiness_by_class"]["classes"]["interior"]
        np.testing.assert_allclose(interior["F"], F[~lattices.puckered(5, 5).boundary_nodes()]
                                   .mean(axis=0), atol=1e-6)
        got[rigid] = interior["F"]
    assert got["include"][0] > got["remove"][0] + 1e-3  # in-plane: only rigid motions


def test_modes_protocol_without_relaxation():
    scene = {"lattice": {"type": "equilateral", "rows": 5, "cols": 5}, "start": {"noise": 0.0},
             "protocol": {"type": "modes", "relax": False}}
    result = run_scene(scene)
    assert (result["nit"], result["method"], result["converged"]) == (0, "none", True)
    assert (result["n_zero"], result["n_floppy"]) == (25 + 3, 25 - 3)
    assert result["files"] == {}


def test_modes_example_through_the_cli(tmp_path, capsys):
    path = ROOT / "examples" / "modes-puckered.toml"
    assert main(["run", str(path), "--json", "--quiet", "--out", str(tmp_path)]) == 0
    result = json.loads(capsys.readouterr().out)
    assert MODES_KEYS <= set(result)
    assert result["n_floppy"] == result["maxwell_floppy"] == 21 and result["n_rigid"] == 6
    mesh = meshio.read(result["files"]["vtu"])
    F = mesh.point_data["floppiness"]
    assert F.shape == (49, 3) and np.all(F[[0, 42], 2] > 0.9)  # the two-spring corners
    assert sorted(k for k in mesh.point_data if k.startswith("mode_")) == [
        f"mode_{j}" for j in range(5)]


@pytest.mark.parametrize("protocol, constraints, message", [
    ({"type": "modes", "rel_tol": 0.0}, {}, "[protocol] rel_tol: expected a number in (0, 1)"),
    ({"type": "modes", "relax": 1}, {}, "[protocol] relax: expected true or false"),
    ({"type": "modes", "max_modes": -1}, {}, "[protocol] max_modes: expected an integer >= 0"),
    ({"type": "modes", "rigid": "keep"}, {}, "[protocol] rigid: "),
    ({"type": "relax", "rigid": "include"}, {},
     "[protocol] rigid: applies only to protocol type 'modes'"),
    ({"type": "relax", "write_modes": True}, {},
     "[protocol] write_modes: applies only to protocol type 'modes'"),
    ({"type": "modes"}, {"fixed": [0]}, "[constraints]: protocol 'modes'"),
])
def test_modes_protocol_validation(protocol, constraints, message):
    with pytest.raises(SceneError) as err:
        load_scene({"lattice": {"rows": 4, "cols": 4}, "protocol": protocol,
                    "constraints": constraints})
    assert str(err.value).startswith(message)


def test_modes_protocol_defaults():
    p = load_scene({"protocol": {"type": "modes"}})["protocol"]
    assert p == {"type": "modes", "relax": True, "rel_tol": 1e-8, "write_modes": False,
                 "max_modes": 10, "rigid": "remove"}
